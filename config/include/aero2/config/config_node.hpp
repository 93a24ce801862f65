// Strict YAML configuration reading.
//
// Every configuration error names the file, the line and the key, and is found at start-up, before anything
// is powered. A ConfigDocument remembers every key that was read; reject_unknown_keys() then fails on the
// first key that no parser asked for, so a misspelt key is an error and never silently ignored.
//
// The YAML library stays behind config_node.cpp: a ConfigNode holds an opaque handle, so no header
// of a module that reads its own section includes the YAML library (scripts/check_layers.py checks it).
//
// Not real-time safe: used only while configuring.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace aero2::config {

// Thrown for every configuration problem. what() is the one line the process prints before exiting.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct DocumentState;  // the parsed file and the keys read so far (config_node.cpp)
struct YamlNode;       // one node of the parsed file (config_node.cpp)

// A view of one YAML mapping in a configuration file, with typed, range-checked accessors. Made by
// ConfigDocument::root() and the accessors; cheap to copy (it shares the document).
class ConfigNode {
 public:
  bool has(std::string_view key) const;
  // Keys present in this mapping, in file order.
  std::vector<std::string> keys() const;

  // A nested mapping; required() fails when it is absent, optional_child() returns nullopt.
  ConfigNode child(std::string_view key) const;
  std::optional<ConfigNode> optional_child(std::string_view key) const;
  // A nested mapping that may be absent: then an empty mapping at that path (all defaults).
  ConfigNode child_or_empty(std::string_view key) const;

  double number(std::string_view key) const;
  double number(std::string_view key, double fallback) const;
  // Range-checked: lo <= value <= hi.
  double number_in(std::string_view key, double fallback, double lo, double hi) const;
  double positive(std::string_view key, double fallback) const;

  long long integer(std::string_view key) const;
  long long integer_in(std::string_view key, long long fallback, long long lo, long long hi) const;

  bool boolean(std::string_view key, bool fallback) const;

  std::string string(std::string_view key) const;
  std::string string(std::string_view key, std::string_view fallback) const;
  // One of the allowed words.
  std::string choice(std::string_view key, std::string_view fallback,
                     const std::vector<std::string>& allowed) const;

  // A list of numbers; expected_size 0 accepts any non-empty length.
  std::vector<double> numbers(std::string_view key, std::size_t expected_size) const;
  std::vector<double> numbers(std::string_view key, const std::vector<double>& fallback,
                              std::size_t expected_size) const;
  std::vector<std::string> strings(std::string_view key, const std::vector<std::string>& fallback) const;
  // A non-empty list of mappings (a reference file's segments); element i's keys are named key[i].name, and
  // reject_unknown_keys() checks them like any other mapping's.
  std::vector<ConfigNode> mappings(std::string_view key) const;

  // A path relative to the configuration file's folder; must_exist checks it is a readable regular file and,
  // when it is not beside the file, looks under the installed share folders (installed_share_folders(),
  // leading ../ dropped); the error names every path tried.
  std::filesystem::path file(std::string_view key, std::string_view fallback, bool must_exist) const;
  std::filesystem::path file(std::string_view key, bool must_exist) const;

  // Fails with file:line:column: path.key: message. Also usable by parsers for cross-field checks.
  [[noreturn]] void fail(std::string_view key, std::string_view message) const;
  [[noreturn]] void fail_here(std::string_view message) const;

  const std::string& path() const { return path_; }
  std::string key_path(std::string_view key) const;
  const std::filesystem::path& file_path() const;

 private:
  friend struct NodeAccess;  // config_node.cpp: the accessors' shared lookups
  ConfigNode(std::shared_ptr<const YamlNode> node, std::shared_ptr<DocumentState> doc, std::string path);

  std::shared_ptr<const YamlNode> node_;
  std::shared_ptr<DocumentState> doc_;
  std::string path_;
};

// Where an installed aero2 keeps its data (policies/, docs/): PREFIX/share/aero2 beside the running program,
// then the folder the build installs to (CMAKE_INSTALL_FULL_DATADIR/aero2).
std::vector<std::filesystem::path> installed_share_folders();
// The places a relative path of a file configured in config_file is looked for, in order.
std::vector<std::filesystem::path> relative_file_candidates(const std::filesystem::path& config_file,
                                                            const std::filesystem::path& relative);

// A loaded configuration file.
class ConfigDocument {
 public:
  // Parses the file; a missing file or a YAML syntax error is a ConfigError with the line.
  static ConfigDocument load_file(const std::filesystem::path& file);
  // For tests and embedded defaults: text with a pretend file name.
  static ConfigDocument load_string(std::string_view text, const std::filesystem::path& pretend_file);

  ConfigNode root() const;
  // Fails on the first key (in file order) that no accessor read.
  void reject_unknown_keys() const;

 private:
  explicit ConfigDocument(std::shared_ptr<DocumentState> state);
  std::shared_ptr<DocumentState> state_;
};

}  // namespace aero2::config
