// Issue 11, strict files: YAML that yaml-cpp accepts but a configuration must refuse (duplicate keys, a
// second document, content after `...`, non-scalar keys, nesting past the guard, a controller period that is
// not a whole multiple of the base tick), safetensors headers with NUL bytes or duplicate keys and tensors
// whose offsets are out of range, and the shipped policies' metadata without machine paths.
#include <catch2/catch.hpp>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/safetensors.hpp"
#include "aero2/system/system_config.hpp"
#include "aero2/train/train_config.hpp"

using aero2::config::ConfigError;
using aero2::ctl::SafetensorsError;
using aero2::ctl::SafetensorsFile;

namespace {

std::string error_for(const std::string& yaml) {
  try {
    (void)aero2::config::load_system_config_string(yaml, "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

// A safetensors image from a raw header text and buffer.
std::vector<std::uint8_t> image(const std::string& header, std::size_t buffer_bytes) {
  std::vector<std::uint8_t> out(8 + header.size() + buffer_bytes, 0);
  const std::uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(n >> (8 * i));
  std::memcpy(out.data() + 8, header.data(), header.size());
  return out;
}

std::string parse_error(const std::vector<std::uint8_t>& bytes) {
  try {
    (void)SafetensorsFile::parse(bytes);
  } catch (const SafetensorsError& e) {
    return e.what();
  }
  return "";
}

const std::string kTensor = R"("w":{"dtype":"F32","shape":[2],"data_offsets":[0,8]})";

}  // namespace

TEST_CASE("YAML: a duplicate key is refused at the second occurrence, naming both lines", "[config]") {
  // Before: the first won and 9999 was never checked.
  CHECK(error_for("loop: {voltage_limit: 24, voltage_limit: 9999}\n") ==
        "test.yaml:1:27: loop.voltage_limit: duplicate key (first at line 1)");
  CHECK(error_for("controller: lqi\nloop:\n  voltage_limit: 20\ncontroller: mpc\n") ==
        "test.yaml:4:1: controller: duplicate key (first at line 1)");
  CHECK(error_for("controllers:\n  lqi:\n    q: [1, 1, 100]\n    q: [1, 1, 1]\n") ==
        "test.yaml:4:5: controllers.lqi.q: duplicate key (first at line 3)");
}

TEST_CASE("YAML: a second document or anything after `...` is refused, not ignored", "[config]") {
  CHECK(error_for("controller: lqi\n---\nloop: {voltage_limit: 9999}\nbogus: 1\n") ==
        "test.yaml:2:1: a second YAML document (after --- or ...): a configuration file is one document");
  CHECK(error_for("controller: lqi\n...\nloop: {voltage_limit: 9999}\n") ==
        "test.yaml:2:1: a second YAML document (after --- or ...): a configuration file is one document");
  CHECK_THAT(error_for("controller: lqi\n---\n"), Catch::StartsWith("test.yaml:2:1: a second YAML document"));
  // One document with its markers and trailing comments is fine.
  CHECK(error_for("---\ncontroller: lqi\n...\n# end\n").empty());
}

TEST_CASE("YAML: a mapping or a list used as a key is a ConfigError with file, line and key", "[config]") {
  // Before: a yaml-cpp conversion exception, no file, no key, exit 1.
  CHECK(error_for("loop:\n  ? {x: 1}\n  : 2\n") ==
        "test.yaml:2:5: loop: a mapping used as a key (keys are plain names)");
  CHECK(error_for("? [a, b]\n: 1\n") ==
        "test.yaml:1:3: (top level): a list used as a key (keys are plain names)");
}

TEST_CASE("YAML: nesting past the guards names the file and the line", "[config]") {
  std::string deep = "loop: ";
  for (int i = 0; i < 100; ++i) deep += "[";
  for (int i = 0; i < 100; ++i) deep += "]";
  const std::string e = error_for(deep + "\n");
  CHECK_THAT(e, Catch::StartsWith("test.yaml:1:") && Catch::Contains("loop[0][0]") &&
                    Catch::Contains("nested deeper than 64 levels"));
  // Past yaml-cpp's own guard (before: "YAML syntax error: bad file").
  std::string deeper = "loop: ";
  for (int i = 0; i < 600; ++i) deeper += "[";
  for (int i = 0; i < 600; ++i) deeper += "]";
  CHECK_THAT(error_for(deeper + "\n"), Catch::StartsWith("test.yaml:1:") &&
                                           Catch::Contains("nested deeper than the YAML reader's limit"));
  // Aliases that expand to a huge tree.
  std::string alias = "a: &a [x, x, x, x, x, x, x, x, x, x]\n";
  for (char c = 'b'; c <= 'f'; ++c) {
    alias += std::string(1, c) + ": &" + c + " [";
    for (int i = 0; i < 10; ++i) alias += std::string(i ? ", *" : "*") + static_cast<char>(c - 1);
    alias += "]\n";
  }
  CHECK(error_for(alias) == "test.yaml:2:8: YAML aliases (*name) are not allowed in a configuration file");
  // fuzz/corpus/config/fuzz_recursive_alias_hang.yaml: an alias inside its own anchor hung yaml-cpp.
  CHECK(error_for("a: &a [x]\nd: &d [*a, *d]\n") ==
        "test.yaml:2:8: YAML aliases (*name) are not allowed in a configuration file");
  // A `*` inside quotes, a comment or a plain word is no alias.
  CHECK_THAT(error_for("a: \"*x\" # *y\nb: 'it''s *z'\nc: x*y\n"), Catch::Contains("a: unknown key"));
}

TEST_CASE("a controller period that is no whole multiple of the base tick names file, line and key",
          "[config]") {
  CHECK(
      error_for("controllers:\n  lqi: {period_ms: 3}\n") ==
      "test.yaml:2:20: controllers.lqi.period_ms: period 3 ms is not a whole multiple of loop.base_period_ms "
      "(2 ms)");
  CHECK(error_for("loop: {base_period_ms: 3}\n") ==
        "test.yaml:1:24: loop.base_period_ms: controllers.lqi runs every 2 ms (its default), not a whole "
        "multiple "
        "of 3 ms");
  CHECK(error_for("loop: {base_period_ms: 1}\ncontrollers: {mpc: {period_ms: 20}}\n").empty());
}

TEST_CASE("safetensors: a NUL byte in the header is refused (before: the JSON ended there)",
          "[safetensors]") {
  const std::string json = "{" + kTensor + "}";
  CHECK_THAT(parse_error(image(json + std::string(8, '\0'), 8)),
             Catch::Contains("NUL byte at offset " + std::to_string(json.size())));
  CHECK_THAT(parse_error(image(json + std::string(1, '\0') + R"({"x":1})", 8)), Catch::Contains("NUL byte"));
  CHECK(parse_error(image(json + "        ", 8)).empty());  // space padding stays valid
}

TEST_CASE("safetensors: duplicate keys in the header or the metadata are refused", "[safetensors]") {
  CHECK_THAT(parse_error(image("{" + kTensor + "," + kTensor + "}", 8)),
             Catch::Contains("duplicate key \"w\""));
  CHECK_THAT(parse_error(image(R"({"__metadata__":{"a":"1","a":"2"},)" + kTensor + "}", 8)),
             Catch::Contains("duplicate key \"a\""));
}

TEST_CASE("safetensors: the tensor whose offsets are out of range is the one named", "[safetensors]") {
  const std::string a = R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]})";
  const std::string b = R"("b":{"dtype":"F32","shape":[2],"data_offsets":[8000,8008]})";
  const std::string c = R"("c":{"dtype":"F32","shape":[2],"data_offsets":[8,16]})";
  // Before: "tensor data ends at byte 8008 ..." or a gap blamed on whichever tensor came next.
  CHECK_THAT(
      parse_error(image("{" + a + "," + b + "," + c + "}", 16)),
      Catch::Contains("tensor \"b\": data_offsets [8000, 8008] run past the end of the buffer (16 bytes)"));
  const std::string overlap = R"("d":{"dtype":"F32","shape":[2],"data_offsets":[4,12]})";
  CHECK_THAT(parse_error(image("{" + a + "," + overlap + "}", 16)),
             Catch::Contains("tensor \"d\" starts at byte 4, inside tensor \"a\""));
}

TEST_CASE("the shipped policies' metadata names no machine's folders", "[safetensors][ppo]") {
  for (const char* name : {"ppo_paper.safetensors", "ppo_integral.safetensors"}) {
    const auto f = SafetensorsFile::load(std::string(AERO2_SOURCE_DIR) + "/policies/" + name);
    INFO(name);
    const auto& m = f.metadata();
    REQUIRE(m.count("command") == 1);
    CHECK(m.at("command").find(" /") == std::string::npos);
    CHECK(m.at("train_config") == m.at("train_config").substr(0, 0) + "train/configs/" +
                                      std::filesystem::path(m.at("train_config")).filename().string());
  }
  // aero2-train's rule: inside the repository relative to it, outside the file name only.
  CHECK(aero2::train::repository_path(std::string(AERO2_SOURCE_DIR) + "/train/configs/ppo_paper.yaml") ==
        "train/configs/ppo_paper.yaml");
  CHECK(aero2::train::repository_path("/tmp/nowhere/p.safetensors") == "p.safetensors");
}

TEST_CASE("YAML: text that is not printable UTF-8 is refused at its position (yaml-cpp hung on it)",
          "[config]") {
  // fuzz/corpus/config/fuzz_invalid_utf8_hang.yaml: the config fuzz target's first finding (a timeout).
  const std::string hang = ",gop: {voltage_limit: 24,\xe0\x89\x90\x93\x8b\x9e\x98\x9d_limit: 9999}\n";
  CHECK(error_for(hang) == "test.yaml:1:26: not printable UTF-8 text (byte 25)");
  CHECK(error_for("a: 1\nb: \xc0\xaf\n") ==
        "test.yaml:2:4: not printable UTF-8 text (byte 8)");  // overlong '/'
  // fuzz/corpus/config/fuzz_control_chars_hang.yaml: valid UTF-8 with control characters (a timeout too).
  // Sized by the literal itself (with its NULs): a hand-counted length once read 2 bytes past its end (ASan).
  static constexpr char kControlChars[] = ",gop: ${voltage\f\0\0_limit: 9999}\n";
  CHECK(error_for(std::string(kControlChars, sizeof kControlChars - 1)) ==
        "test.yaml:1:16: not printable UTF-8 text (byte 15)");
  CHECK(error_for("a: 1\tb\r\n") != "");  // tab and CR are fine (the error is the value, not the text)
  CHECK_THAT(error_for("a: 1\tb\r\n"), !Catch::Contains("printable"));
  CHECK(error_for("a: \xc2\x9b\n") == "test.yaml:1:4: not printable UTF-8 text (byte 3)");      // C1 CSI
  CHECK(error_for("a: \xed\xa0\x80\n") == "test.yaml:1:4: not printable UTF-8 text (byte 3)");  // a surrogate
  CHECK(error_for("a: \xf0\x9f\x9a\x81\n") != "");  // valid: unknown key only
  CHECK_THAT(error_for("a: \xf0\x9f\x9a\x81\n"), Catch::Contains("a: unknown key"));
}
