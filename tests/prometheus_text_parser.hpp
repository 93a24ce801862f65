// A parser of the Prometheus text exposition format (version 0.0.4), written for the tests of aero2d's
// metrics endpoint so that they check the body as a scraper would, not with a grep:
// https://prometheus.io/docs/instrumenting/exposition_formats/
//
//   # HELP <name> <docstring, escapes \\ and \n>
//   # TYPE <name> counter|gauge|histogram|summary|untyped
//   <name>[{<label>="<value, escapes \\ \" \n>",...}] <value> [<timestamp ms>]
//
// Values are Go floats: decimals, exponents, NaN, +Inf, -Inf (case-insensitive, as Go's ParseFloat reads
// them). A syntax error throws std::runtime_error naming the line. validate() adds the semantic rules: one
// TYPE per family before its samples, samples only of declared families (histogram: _bucket with le, _sum,
// _count; summary: quantile, _sum, _count), no duplicate series, histogram buckets cumulative
// (non-decreasing in le), a le="+Inf" bucket equal to _count.
#pragma once

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace aero2::test::prom {

struct Sample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0.0;
  std::optional<long long> timestamp_ms;
  int line = 0;
};

struct Family {
  std::string type = "untyped";
  std::string help;
  bool has_type = false, has_help = false;
};

struct Exposition {
  std::map<std::string, Family> families;
  std::vector<Sample> samples;

  // The samples named `name` whose labels include `match`.
  std::vector<const Sample*> find(const std::string& name,
                                  const std::map<std::string, std::string>& match = {}) const {
    std::vector<const Sample*> out;
    for (const auto& s : samples) {
      if (s.name != name) continue;
      bool all = true;
      for (const auto& [k, v] : match) {
        const auto it = s.labels.find(k);
        all = all && it != s.labels.end() && it->second == v;
      }
      if (all) out.push_back(&s);
    }
    return out;
  }
  // The one sample named `name` with labels including `match`; throws unless exactly one.
  double value(const std::string& name, const std::map<std::string, std::string>& match = {}) const {
    const auto found = find(name, match);
    if (found.size() != 1)
      throw std::runtime_error(name + ": " + std::to_string(found.size()) + " samples, expected 1");
    return found.front()->value;
  }
};

namespace detail {

[[noreturn]] inline void fail(int line, const std::string& what) {
  throw std::runtime_error("exposition line " + std::to_string(line) + ": " + what);
}

inline bool name_start(char c) {
  return std::isalpha(static_cast<unsigned char>(c)) != 0 || c == '_' || c == ':';
}
inline bool name_char(char c) {
  return name_start(c) || std::isdigit(static_cast<unsigned char>(c)) != 0;
}
inline bool label_start(char c) {
  return std::isalpha(static_cast<unsigned char>(c)) != 0 || c == '_';
}
inline bool label_char(char c) {
  return label_start(c) || std::isdigit(static_cast<unsigned char>(c)) != 0;
}

class Cursor {
 public:
  Cursor(const std::string& text, int line) : t_(text), line_(line) {}
  bool done() const { return i_ >= t_.size(); }
  char peek() const { return done() ? '\0' : t_[i_]; }
  char next() {
    if (done()) fail(line_, "unexpected end of line");
    return t_[i_++];
  }
  void skip_blanks() {
    while (!done() && (t_[i_] == ' ' || t_[i_] == '\t')) ++i_;
  }
  void expect(char c) {
    if (next() != c) fail(line_, std::string("expected '") + c + "'");
  }
  std::string metric_name() {
    if (!name_start(peek())) fail(line_, "expected a metric name");
    const std::size_t start = i_;
    while (!done() && name_char(t_[i_])) ++i_;
    return t_.substr(start, i_ - start);
  }
  std::string label_name() {
    if (!label_start(peek())) fail(line_, "expected a label name");
    const std::size_t start = i_;
    while (!done() && label_char(t_[i_])) ++i_;
    return t_.substr(start, i_ - start);
  }
  // A double-quoted label value with \\, \" and \n escapes.
  std::string label_value() {
    expect('"');
    std::string out;
    for (;;) {
      const char c = next();
      if (c == '"') return out;
      if (c == '\\') {
        const char e = next();
        if (e == '\\')
          out += '\\';
        else if (e == '"')
          out += '"';
        else if (e == 'n')
          out += '\n';
        else
          fail(line_, std::string("invalid escape \\") + e + " in a label value");
      } else {
        out += c;
      }
    }
  }
  std::string token() {
    const std::size_t start = i_;
    while (!done() && t_[i_] != ' ' && t_[i_] != '\t') ++i_;
    return t_.substr(start, i_ - start);
  }
  std::string rest() {
    std::string r = t_.substr(std::min(i_, t_.size()));
    i_ = t_.size();
    return r;
  }
  int line() const { return line_; }

 private:
  const std::string& t_;
  std::size_t i_ = 0;
  int line_;
};

inline std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// A Go float: what Prometheus' parser accepts.
inline double parse_value(const std::string& tok, int line) {
  const std::string l = lower(tok);
  if (l == "nan") return std::nan("");
  if (l == "+inf" || l == "inf") return INFINITY;
  if (l == "-inf") return -INFINITY;
  if (tok.empty()) fail(line, "missing value");
  // Digits, sign, point and exponent only (strtod alone would take hex floats and "infinity").
  for (const char c : tok) {
    if (std::isdigit(static_cast<unsigned char>(c)) == 0 && c != '+' && c != '-' && c != '.' && c != 'e' &&
        c != 'E')
      fail(line, "invalid value '" + tok + "'");
  }
  char* end = nullptr;
  const double v = std::strtod(tok.c_str(), &end);
  if (end != tok.c_str() + tok.size()) fail(line, "invalid value '" + tok + "'");
  return v;
}

inline std::string unescape_help(const std::string& s, int line) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '\\') {
      out += s[i];
      continue;
    }
    if (++i >= s.size()) fail(line, "dangling backslash in HELP");
    if (s[i] == '\\')
      out += '\\';
    else if (s[i] == 'n')
      out += '\n';
    else
      fail(line, std::string("invalid escape \\") + s[i] + " in HELP");
  }
  return out;
}

// The family a sample line belongs to: its own name, or the name without _bucket/_sum/_count for a
// histogram or summary family.
inline std::string family_of(const Exposition& e, const std::string& name) {
  for (const char* suffix : {"_bucket", "_sum", "_count"}) {
    const std::string sfx = suffix;
    if (name.size() > sfx.size() && name.compare(name.size() - sfx.size(), sfx.size(), sfx) == 0) {
      const std::string base = name.substr(0, name.size() - sfx.size());
      const auto it = e.families.find(base);
      if (it != e.families.end() && (it->second.type == "histogram" || it->second.type == "summary") &&
          (sfx != "_bucket" || it->second.type == "histogram"))
        return base;
    }
  }
  return name;
}

}  // namespace detail

// Syntax only (see validate() for the rules across lines).
inline Exposition parse(const std::string& body) {
  using namespace detail;
  Exposition e;
  std::set<std::string> sampled;  // families that have had samples (TYPE must come first)
  int number = 0;
  std::size_t pos = 0;
  while (pos < body.size()) {
    std::size_t nl = body.find('\n', pos);
    if (nl == std::string::npos) nl = body.size();
    const std::string text = body.substr(pos, nl - pos);
    pos = nl + 1;
    ++number;
    Cursor c(text, number);
    c.skip_blanks();
    if (c.done()) continue;
    if (c.peek() == '#') {
      c.next();
      c.skip_blanks();
      const std::string keyword = c.token();
      if (keyword != "HELP" && keyword != "TYPE") continue;  // any other comment
      c.skip_blanks();
      const std::string name = c.metric_name();
      Family& f = e.families[name];
      if (keyword == "TYPE") {
        c.skip_blanks();
        const std::string type = c.token();
        static const std::set<std::string> types{"counter", "gauge", "histogram", "summary", "untyped"};
        if (types.count(type) == 0) fail(number, "unknown type '" + type + "'");
        if (f.has_type) fail(number, "second TYPE line for " + name);
        if (sampled.count(name) != 0) fail(number, "TYPE of " + name + " after its samples");
        c.skip_blanks();
        if (!c.done()) fail(number, "text after the type");
        f.type = type;
        f.has_type = true;
      } else {
        if (f.has_help) fail(number, "second HELP line for " + name);
        std::string help;
        if (c.peek() == ' ' || c.peek() == '\t') {
          c.next();
          help = c.rest();
        } else if (!c.done()) {
          fail(number, "expected a blank after the metric name");
        }
        f.help = unescape_help(help, number);
        f.has_help = true;
      }
      continue;
    }
    Sample s;
    s.line = number;
    s.name = c.metric_name();
    bool blank = c.peek() == ' ' || c.peek() == '\t';
    c.skip_blanks();
    if (c.peek() == '{') {
      c.next();
      for (;;) {
        c.skip_blanks();
        if (c.peek() == '}') {
          c.next();
          break;
        }
        const std::string label = c.label_name();
        c.skip_blanks();
        c.expect('=');
        c.skip_blanks();
        const std::string value = c.label_value();
        if (!s.labels.emplace(label, value).second) fail(number, "label " + label + " twice");
        c.skip_blanks();
        const char sep = c.next();
        if (sep == '}') break;
        if (sep != ',') fail(number, "expected ',' or '}' in the label set");
      }
      blank = c.peek() == ' ' || c.peek() == '\t';
    }
    if (!blank) fail(number, "expected a blank before the value");
    c.skip_blanks();
    s.value = parse_value(c.token(), number);
    c.skip_blanks();
    if (!c.done()) {
      const std::string ts = c.token();
      char* end = nullptr;
      const long long v = std::strtoll(ts.c_str(), &end, 10);
      if (ts.empty() || end != ts.c_str() + ts.size()) fail(number, "invalid timestamp '" + ts + "'");
      s.timestamp_ms = v;
      c.skip_blanks();
      if (!c.done()) fail(number, "text after the timestamp");
    }
    sampled.insert(family_of(e, s.name));
    e.samples.push_back(std::move(s));
  }
  return e;
}

// The rules across lines; throws std::runtime_error naming the rule broken.
inline void validate(const Exposition& e) {
  using detail::fail;
  std::set<std::pair<std::string, std::map<std::string, std::string>>> series;
  // histogram family → labels without le → (le → cumulative count), and _count
  std::map<std::string, std::map<std::map<std::string, std::string>, std::vector<std::pair<double, double>>>>
      buckets;
  std::map<std::string, std::map<std::map<std::string, std::string>, double>> counts;
  for (const auto& s : e.samples) {
    if (!series.emplace(s.name, s.labels).second) fail(s.line, "duplicate series " + s.name);
    const std::string fam = detail::family_of(e, s.name);
    const auto it = e.families.find(fam);
    if (it == e.families.end() || !it->second.has_type) fail(s.line, s.name + " has no TYPE line");
    const std::string& type = it->second.type;
    const bool sub = s.name != fam;
    if ((type == "counter" || type == "gauge" || type == "untyped") && sub)
      fail(s.line, "suffixed sample of a " + type);
    if (type == "counter" && !(s.value >= 0.0) && !std::isnan(s.value)) fail(s.line, "negative counter");
    if (type == "histogram") {
      if (!sub) fail(s.line, "histogram sample without _bucket/_sum/_count");
      auto labels = s.labels;
      if (s.name == fam + "_bucket") {
        const auto le = labels.find("le");
        if (le == labels.end()) fail(s.line, "bucket without le");
        const double bound = detail::parse_value(le->second, s.line);
        labels.erase(le);
        buckets[fam][labels].emplace_back(bound, s.value);
      } else if (s.name == fam + "_count") {
        counts[fam][labels] = s.value;
      }
    }
    if (type == "summary" && !sub && s.labels.count("quantile") == 0)
      fail(s.line, "summary without quantile");
  }
  for (auto& [fam, by_labels] : buckets) {
    for (auto& [labels, list] : by_labels) {
      std::sort(list.begin(), list.end());
      for (std::size_t i = 1; i < list.size(); ++i) {
        if (list[i].first == list[i - 1].first) fail(0, fam + ": two buckets with the same le");
        if (list[i].second < list[i - 1].second) fail(0, fam + ": buckets not cumulative");
      }
      if (list.empty() || !std::isinf(list.back().first)) fail(0, fam + ": no le=\"+Inf\" bucket");
      const auto c = counts[fam].find(labels);
      if (c == counts[fam].end()) fail(0, fam + ": no _count");
      if (c->second != list.back().second) fail(0, fam + ": le=\"+Inf\" bucket != _count");
    }
  }
}

}  // namespace aero2::test::prom
