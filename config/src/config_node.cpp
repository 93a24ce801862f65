#include "aero2/config/config_node.hpp"

#include <yaml-cpp/depthguard.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

namespace aero2::config {

struct DocumentState {
  std::filesystem::path file;
  YAML::Node root;
  std::set<std::string> read_paths;  // "a.b.c" for every key an accessor asked for
};

// The yaml-cpp node behind a ConfigNode (the header only names it).
struct YamlNode {
  YAML::Node node;
};

// The lookups every accessor shares, kept here so that the header needs no yaml-cpp type.
struct NodeAccess {
  static const YAML::Node& self(const ConfigNode& c) { return c.node_->node; }

  // The value of key (undefined when absent), marking the key as read.
  static YAML::Node get(const ConfigNode& c, std::string_view key) {
    c.doc_->read_paths.insert(c.key_path(key));
    const YAML::Node& map = self(c);  // const: operator[] must never insert
    if (!map.IsMap()) return YAML::Node(YAML::NodeType::Undefined);
    return map[std::string(key)];
  }

  static std::string where(const ConfigNode& c, const YAML::Node& node) {
    std::ostringstream s;
    s << c.doc_->file.string();
    const auto mark = node.Mark();
    if (mark.line >= 0) s << ":" << (mark.line + 1) << ":" << (mark.column + 1);
    return s.str();
  }

  static ConfigNode make(const YAML::Node& node, std::shared_ptr<DocumentState> doc, std::string path) {
    return ConfigNode(std::make_shared<const YamlNode>(YamlNode{node}), std::move(doc), std::move(path));
  }
};

namespace {

std::string describe(const YAML::Node& n) {
  if (n.IsScalar()) return "'" + n.Scalar() + "'";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a mapping";
  return "nothing";
}

std::string format_number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

constexpr int kMaxNesting = 64;             // mappings and lists; the real files nest 4 levels
constexpr std::size_t kMaxNodes = 100'000;  // aliases can make a small file a huge tree: refuse it

std::string mark_text(const std::filesystem::path& file, const YAML::Mark& mark) {
  std::ostringstream s;
  s << file.string();
  if (mark.line >= 0) s << ":" << (mark.line + 1) << ":" << (mark.column + 1);
  return s.str();
}

// yaml-cpp keeps the first of two equal keys and never shows the second; it also lets a mapping or a list be
// a key, which the accessors cannot name. Both are refused here, for the whole tree, before any parser reads
// it, with the file, line and key.
void check_structure(const YAML::Node& node, const std::string& path, const std::filesystem::path& file,
                     int depth, std::size_t& budget) {
  const std::string here = path.empty() ? "(top level)" : path;
  if (budget == 0)
    throw ConfigError(mark_text(file, node.Mark()) + ": " + here + ": more than " +
                      std::to_string(kMaxNodes) + " YAML nodes (aliases expanding?)");
  --budget;
  if (depth > kMaxNesting)
    throw ConfigError(mark_text(file, node.Mark()) + ": " + here + ": nested deeper than " +
                      std::to_string(kMaxNesting) + " levels");
  if (node.IsMap()) {
    std::map<std::string, int> seen;  // key -> line of its first occurrence
    for (const auto& kv : node) {
      if (!kv.first.IsScalar()) {
        throw ConfigError(mark_text(file, kv.first.Mark()) + ": " + here + ": " + describe(kv.first) +
                          " used as a key (keys are plain names)");
      }
      const std::string& key = kv.first.Scalar();
      const std::string full = path.empty() ? key : path + "." + key;
      const auto [it, fresh] = seen.emplace(key, kv.first.Mark().line + 1);
      if (!fresh) {
        throw ConfigError(mark_text(file, kv.first.Mark()) + ": " + full + ": duplicate key (first at line " +
                          std::to_string(it->second) + ")");
      }
      check_structure(kv.second, full, file, depth + 1, budget);
    }
  } else if (node.IsSequence()) {
    std::size_t i = 0;
    for (const auto& e : node)
      check_structure(e, here + "[" + std::to_string(i++) + "]", file, depth + 1, budget);
  }
}

// The position of the first byte that is not valid UTF-8 (overlong forms, surrogates and code points past
// U+10FFFF included) or starts a character outside YAML's printable set (control characters), or npos.
// yaml-cpp 0.7 loops without end, allocating, on some such input (found by the config fuzz target:
// fuzz/corpus/config/fuzz_invalid_utf8_hang.yaml, fuzz_control_chars_hang.yaml).
std::size_t invalid_utf8(std::string_view t) {
  std::size_t i = 0;
  while (i < t.size()) {
    const auto c = static_cast<unsigned char>(t[i]);
    std::size_t n = 0;
    unsigned lo = 0x80, hi = 0xBF;  // the allowed range of the second byte
    if (c < 0x80) {
      // YAML's printable set: no C0 control character but tab, LF and CR, no DEL.
      if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7F) return i;
      ++i;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      n = 1;
      if (c == 0xC2 && i + 1 < t.size() && static_cast<unsigned char>(t[i + 1]) < 0xA0 &&
          static_cast<unsigned char>(t[i + 1]) != 0x85)
        return i;  // C1 control characters (NEL, U+0085, is a line break)
    } else if (c >= 0xE0 && c <= 0xEF) {
      n = 2;
      if (c == 0xE0) lo = 0xA0;
      if (c == 0xED) hi = 0x9F;
    } else if (c >= 0xF0 && c <= 0xF4) {
      n = 3;
      if (c == 0xF0) lo = 0x90;
      if (c == 0xF4) hi = 0x8F;
    } else {
      return i;
    }
    for (std::size_t k = 1; k <= n; ++k) {
      if (i + k >= t.size()) return i;
      const auto b = static_cast<unsigned char>(t[i + k]);
      if (k == 1 ? (b < lo || b > hi) : (b < 0x80 || b > 0xBF)) return i;
    }
    i += n + 1;
  }
  return std::string_view::npos;
}

// The position of the first alias (`*name`) outside quotes and comments, or npos. yaml-cpp 0.7 hangs on an
// alias inside its own anchor's value (`d: &d [*d]`, the config fuzz target's third finding:
// fuzz/corpus/config/fuzz_recursive_alias_hang.yaml), and aliases can expand a small file into a huge tree;
// no configuration needs them. A `*` at the start of a token is always an alias in YAML (block scalars
// aside, which configurations do not use: a `*` there is refused too).
std::size_t alias_position(std::string_view t) {
  bool single = false, dbl = false;
  for (std::size_t i = 0; i < t.size(); ++i) {
    const char c = t[i];
    if (dbl) {
      if (c == '\\') {
        ++i;
      } else if (c == '"') {
        dbl = false;
      }
      continue;
    }
    if (single) {
      if (c == '\'') {
        if (i + 1 < t.size() && t[i + 1] == '\'') {
          ++i;
        } else {
          single = false;
        }
      }
      continue;
    }
    const bool token_start =
        i == 0 || std::string_view(" \t\r\n[{,").find(t[i - 1]) != std::string_view::npos;
    if (c == '#' && (i == 0 || t[i - 1] == ' ' || t[i - 1] == '\t' || t[i - 1] == '\n')) {
      const auto nl = t.find('\n', i);
      if (nl == std::string_view::npos) break;
      i = nl;
    } else if (token_start && c == '"') {
      dbl = true;
    } else if (token_start && c == '\'') {
      single = true;
    } else if (token_start && c == '*') {
      return i;
    }
  }
  return std::string_view::npos;
}

// The line of the marker that starts a second document: a `---` after content, or a `...` with content after
// it; 0 when the text is one document. (yaml-cpp's LoadAll would say so too, but it allocates without end on
// a stray ',' at the top level: the config fuzz target's findings, fuzz/corpus/config/fuzz_*_hang.yaml.)
int second_document_line(std::string_view text) {
  int line = 1;
  bool content = false;
  int end_marker = 0;  // the line of a `...` after content
  std::size_t pos = 0;
  while (pos < text.size()) {
    const std::size_t nl = std::min(text.find('\n', pos), text.size());
    const std::string_view l = text.substr(pos, nl - pos);
    const bool marker = (l.substr(0, 3) == "---" || l.substr(0, 3) == "...") &&
                        (l.size() == 3 || l[3] == ' ' || l[3] == '\t' || l[3] == '\r');
    const auto first = l.find_first_not_of(" \t\r");
    const bool has_content = !marker && first != std::string_view::npos && l[first] != '#';
    if (marker && content && l[0] == '-') return end_marker != 0 ? end_marker : line;
    if (marker && content && l[0] == '.' && end_marker == 0) end_marker = line;
    if (has_content && end_marker != 0) return end_marker;
    if (has_content) content = true;
    pos = nl + 1;
    ++line;
  }
  return 0;
}

void walk_unknown(const YAML::Node& node, const std::string& path, const DocumentState& doc) {
  if (node.IsSequence()) {
    // A list's mappings are read by ConfigNode::mappings() as key[i]; a list of scalars has no keys.
    std::size_t i = 0;
    for (const auto& e : node) walk_unknown(e, path + "[" + std::to_string(i++) + "]", doc);
    return;
  }
  if (!node.IsMap()) return;
  for (const auto& kv : node) {
    const std::string key = kv.first.as<std::string>();
    const std::string full = path.empty() ? key : path + "." + key;
    if (doc.read_paths.count(full) == 0) {
      const auto mark = kv.first.Mark();
      std::ostringstream msg;
      msg << doc.file.string() << ":" << (mark.line + 1) << ":" << (mark.column + 1) << ": " << full
          << ": unknown key";
      throw ConfigError(msg.str());
    }
    walk_unknown(kv.second, full, doc);
  }
}

}  // namespace

ConfigNode::ConfigNode(std::shared_ptr<const YamlNode> node, std::shared_ptr<DocumentState> doc,
                       std::string path)
    : node_(std::move(node)), doc_(std::move(doc)), path_(std::move(path)) {}

const std::filesystem::path& ConfigNode::file_path() const {
  return doc_->file;
}

std::string ConfigNode::key_path(std::string_view key) const {
  return path_.empty() ? std::string(key) : path_ + "." + std::string(key);
}

void ConfigNode::fail(std::string_view key, std::string_view message) const {
  const YAML::Node& self = NodeAccess::self(*this);
  YAML::Node at = self.IsMap() && self[std::string(key)] ? self[std::string(key)] : self;
  throw ConfigError(NodeAccess::where(*this, at) + ": " + key_path(key) + ": " + std::string(message));
}

void ConfigNode::fail_here(std::string_view message) const {
  throw ConfigError(NodeAccess::where(*this, NodeAccess::self(*this)) + ": " +
                    (path_.empty() ? "(top level)" : path_) + ": " + std::string(message));
}

bool ConfigNode::has(std::string_view key) const {
  const YAML::Node& self = NodeAccess::self(*this);  // const: operator[] must never insert
  return self.IsMap() && static_cast<bool>(self[std::string(key)]);
}

std::vector<std::string> ConfigNode::keys() const {
  std::vector<std::string> out;
  const YAML::Node& self = NodeAccess::self(*this);
  if (!self.IsMap()) return out;
  for (const auto& kv : self) out.push_back(kv.first.as<std::string>());
  return out;
}

ConfigNode ConfigNode::child(std::string_view key) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) fail_here("missing required section '" + std::string(key) + "'");
  if (!n.IsMap()) fail(key, "expected a mapping, got " + describe(n));
  return NodeAccess::make(n, doc_, key_path(key));
}

std::optional<ConfigNode> ConfigNode::optional_child(std::string_view key) const {
  if (!has(key)) {
    doc_->read_paths.insert(key_path(key));
    return std::nullopt;
  }
  return child(key);
}

ConfigNode ConfigNode::child_or_empty(std::string_view key) const {
  if (auto c = optional_child(key)) return *c;
  return NodeAccess::make(YAML::Node(YAML::NodeType::Map), doc_, key_path(key));
}

double ConfigNode::number(std::string_view key) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) fail_here("missing required key '" + std::string(key) + "'");
  if (!n.IsScalar()) fail(key, "expected a number, got " + describe(n));
  double v = 0.0;
  if (!YAML::convert<double>::decode(n, v) || !std::isfinite(v)) {
    fail(key, "expected a finite number, got " + describe(n));
  }
  return v;
}

double ConfigNode::number(std::string_view key, double fallback) const {
  if (!has(key)) {
    NodeAccess::get(*this, key);
    return fallback;
  }
  return number(key);
}

double ConfigNode::number_in(std::string_view key, double fallback, double lo, double hi) const {
  const double v = number(key, fallback);
  if (v < lo || v > hi) {
    fail(key,
         "must be within [" + format_number(lo) + ", " + format_number(hi) + "], got " + format_number(v));
  }
  return v;
}

double ConfigNode::positive(std::string_view key, double fallback) const {
  const double v = number(key, fallback);
  if (!(v > 0.0)) fail(key, "must be > 0, got " + format_number(v));
  return v;
}

long long ConfigNode::integer(std::string_view key) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) fail_here("missing required key '" + std::string(key) + "'");
  long long v = 0;
  if (!n.IsScalar() || !YAML::convert<long long>::decode(n, v)) {
    fail(key, "expected an integer, got " + describe(n));
  }
  return v;
}

long long ConfigNode::integer_in(std::string_view key, long long fallback, long long lo, long long hi) const {
  long long v = fallback;
  if (has(key)) {
    v = integer(key);
  } else {
    NodeAccess::get(*this, key);
  }
  if (v < lo || v > hi) {
    fail(key,
         "must be within [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + std::to_string(v));
  }
  return v;
}

bool ConfigNode::boolean(std::string_view key, bool fallback) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) return fallback;
  bool v = false;
  if (!n.IsScalar() || !YAML::convert<bool>::decode(n, v)) {
    fail(key, "expected true or false, got " + describe(n));
  }
  return v;
}

std::string ConfigNode::string(std::string_view key) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) fail_here("missing required key '" + std::string(key) + "'");
  if (!n.IsScalar()) fail(key, "expected a string, got " + describe(n));
  return n.Scalar();
}

std::string ConfigNode::string(std::string_view key, std::string_view fallback) const {
  if (!has(key)) {
    NodeAccess::get(*this, key);
    return std::string(fallback);
  }
  return string(key);
}

std::string ConfigNode::choice(std::string_view key, std::string_view fallback,
                               const std::vector<std::string>& allowed) const {
  std::string v = string(key, fallback);
  for (const auto& a : allowed) {
    if (a == v) return v;
  }
  std::string list;
  for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
  fail(key, "must be one of " + list + ", got '" + v + "'");
}

std::vector<double> ConfigNode::numbers(std::string_view key, std::size_t expected_size) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) fail_here("missing required key '" + std::string(key) + "'");
  if (!n.IsSequence()) fail(key, "expected a list of numbers, got " + describe(n));
  std::vector<double> out;
  for (const auto& e : n) {
    double v = 0.0;
    if (!e.IsScalar() || !YAML::convert<double>::decode(e, v) || !std::isfinite(v)) {
      fail(key, "expected a list of finite numbers, found " + describe(e));
    }
    out.push_back(v);
  }
  if (expected_size != 0 && out.size() != expected_size) {
    fail(key, "expected " + std::to_string(expected_size) + " numbers, got " + std::to_string(out.size()));
  }
  if (out.empty()) fail(key, "expected a non-empty list");
  return out;
}

std::vector<double> ConfigNode::numbers(std::string_view key, const std::vector<double>& fallback,
                                        std::size_t expected_size) const {
  if (!has(key)) {
    NodeAccess::get(*this, key);
    return fallback;
  }
  return numbers(key, expected_size);
}

std::vector<std::string> ConfigNode::strings(std::string_view key,
                                             const std::vector<std::string>& fallback) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) return fallback;
  if (!n.IsSequence()) fail(key, "expected a list of strings, got " + describe(n));
  std::vector<std::string> out;
  for (const auto& e : n) {
    if (!e.IsScalar()) fail(key, "expected a list of strings, found " + describe(e));
    out.push_back(e.Scalar());
  }
  return out;
}

std::vector<ConfigNode> ConfigNode::mappings(std::string_view key) const {
  auto n = NodeAccess::get(*this, key);
  if (!n) fail_here("missing required key '" + std::string(key) + "'");
  if (!n.IsSequence()) fail(key, "expected a list of mappings, got " + describe(n));
  std::vector<ConfigNode> out;
  std::size_t i = 0;
  for (const auto& e : n) {
    const std::string path = key_path(key) + "[" + std::to_string(i++) + "]";
    if (!e.IsMap()) {
      throw ConfigError(NodeAccess::where(*this, e) + ": " + path + ": expected a mapping, got " +
                        describe(e));
    }
    out.push_back(NodeAccess::make(e, doc_, path));
  }
  if (out.empty()) fail(key, "expected a non-empty list");
  return out;
}

std::vector<std::filesystem::path> installed_share_folders() {
  std::vector<std::filesystem::path> out;
  // Beside the running program: PREFIX/bin/aero2d → PREFIX/share/aero2 (an install under any prefix or
  // DESTDIR), then the folder this build was configured to install to.
  std::error_code ec;
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) out.push_back((exe.parent_path().parent_path() / "share" / "aero2").lexically_normal());
#ifdef AERO2_INSTALL_SHARE_DIR
  const std::filesystem::path configured(AERO2_INSTALL_SHARE_DIR);
  if (std::find(out.begin(), out.end(), configured) == out.end()) out.push_back(configured);
#endif
  return out;
}

std::vector<std::filesystem::path> relative_file_candidates(const std::filesystem::path& config_file,
                                                            const std::filesystem::path& relative) {
  std::vector<std::filesystem::path> out{(config_file.parent_path() / relative).lexically_normal()};
  // The source tree keeps configs/ beside policies/, so its paths begin with ../; in the installed share
  // folder the same files are share/aero2/policies/...: drop the leading ../ components there.
  std::filesystem::path inside;
  bool leading = true;
  for (const auto& part : relative) {
    if (leading && (part == ".." || part == ".")) continue;
    leading = false;
    inside /= part;
  }
  if (!inside.empty()) {
    for (const auto& share : installed_share_folders()) {
      const auto p = (share / inside).lexically_normal();
      if (std::find(out.begin(), out.end(), p) == out.end()) out.push_back(p);
    }
  }
  return out;
}

std::filesystem::path ConfigNode::file(std::string_view key, std::string_view fallback,
                                       bool must_exist) const {
  const std::string raw = string(key, fallback);
  if (raw.empty()) fail(key, "must name a file");
  std::filesystem::path p(raw);
  if (!p.is_relative()) {
    if (must_exist) {
      std::error_code ec;
      if (!std::filesystem::is_regular_file(p, ec)) fail(key, "file not found: " + p.string());
      std::ifstream probe(p);
      if (!probe) fail(key, "file not readable: " + p.string());
    }
    return p;
  }
  const auto candidates = relative_file_candidates(doc_->file, p);
  if (!must_exist) return doc_->file.parent_path() / p;
  std::string tried;
  for (const auto& c : candidates) {
    std::error_code ec;
    if (std::filesystem::is_regular_file(c, ec)) {
      std::ifstream probe(c);
      if (!probe) fail(key, "file not readable: " + c.string());
      return c;
    }
    tried += (tried.empty() ? "" : ", ") + c.string();
  }
  fail(key, "file not found: " + raw + " (tried " + tried +
                "; a relative path is read from the configuration file's folder: give an absolute path, or "
                "copy the file to where the path points)");
}

std::filesystem::path ConfigNode::file(std::string_view key, bool must_exist) const {
  if (!has(key)) fail_here("missing required key '" + std::string(key) + "'");
  return file(key, "", must_exist);
}

ConfigDocument::ConfigDocument(std::shared_ptr<DocumentState> state) : state_(std::move(state)) {}

ConfigDocument ConfigDocument::load_file(const std::filesystem::path& file) {
  std::ifstream in(file);
  std::error_code ec;
  if (!in || std::filesystem::is_directory(file, ec)) {
    throw ConfigError(file.string() + ": cannot read configuration file");
  }
  std::stringstream text;
  text << in.rdbuf();
  return load_string(text.str(), file);
}

ConfigDocument ConfigDocument::load_string(std::string_view text, const std::filesystem::path& pretend_file) {
  auto state = std::make_shared<DocumentState>();
  state->file = pretend_file;
  if (const auto bad = invalid_utf8(text); bad != std::string_view::npos) {
    const auto before = text.substr(0, bad);
    const auto line = std::count(before.begin(), before.end(), '\n') + 1;
    const auto nl = before.rfind('\n');
    const auto column = bad - (nl == std::string_view::npos ? 0 : nl + 1) + 1;
    throw ConfigError(pretend_file.string() + ":" + std::to_string(line) + ":" + std::to_string(column) +
                      ": not printable UTF-8 text (byte " + std::to_string(bad) + ")");
  }
  if (const auto alias = alias_position(text); alias != std::string_view::npos) {
    const auto before = text.substr(0, alias);
    const auto line = std::count(before.begin(), before.end(), '\n') + 1;
    const auto nl = before.rfind('\n');
    const auto column = alias - (nl == std::string_view::npos ? 0 : nl + 1) + 1;
    throw ConfigError(pretend_file.string() + ":" + std::to_string(line) + ":" + std::to_string(column) +
                      ": YAML aliases (*name) are not allowed in a configuration file");
  }
  if (const int line = second_document_line(text); line > 0) {
    throw ConfigError(pretend_file.string() + ":" + std::to_string(line) +
                      ":1: a second YAML document (after --- or ...): a configuration file is one document");
  }
  try {
    // Load, not LoadAll: see second_document_line().
    state->root = YAML::Load(std::string(text));
  } catch (const YAML::DeepRecursion& e) {
    throw ConfigError(mark_text(pretend_file, e.mark) + ": nested deeper than the YAML reader's limit (" +
                      std::to_string(e.depth()) + " levels)");
  } catch (const YAML::Exception& e) {
    std::ostringstream msg;
    msg << pretend_file.string() << ":" << (e.mark.line + 1) << ":" << (e.mark.column + 1)
        << ": YAML syntax error: " << e.msg;
    throw ConfigError(msg.str());
  }
  if (!state->root || state->root.IsNull()) state->root = YAML::Node(YAML::NodeType::Map);
  if (!state->root.IsMap())
    throw ConfigError(pretend_file.string() + ":1:1: the top level must be a mapping");
  std::size_t budget = kMaxNodes;
  check_structure(state->root, "", pretend_file, 0, budget);
  return ConfigDocument(std::move(state));
}

ConfigNode ConfigDocument::root() const {
  return NodeAccess::make(state_->root, state_, "");
}

void ConfigDocument::reject_unknown_keys() const {
  walk_unknown(state_->root, "", *state_);
}

}  // namespace aero2::config
