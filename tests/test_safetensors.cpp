// safetensors reader/writer: round trips, and refusal of malformed or hostile files (format: docs/ppo.md,
// "The policy file").
#include <catch2/catch.hpp>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "aero2/controllers/ppo_policy.hpp"
#include "aero2/controllers/safetensors.hpp"

using aero2::ctl::Dtype;
using aero2::ctl::SafetensorsError;
using aero2::ctl::SafetensorsFile;

namespace {

std::vector<std::uint8_t> sample_file() {
  return aero2::ctl::encode_safetensors(
      {{"a", {2, 3}, {1, 2, 3, 4, 5, 6}}, {"b", {1}, {-0.5F}}, {"empty", {0}, {}}},
      {{"format", "test"}, {"note", "ünïcode"}});
}

// A file from a header text and a raw buffer.
std::vector<std::uint8_t> raw_file(const std::string& header, std::size_t buffer_bytes) {
  std::vector<std::uint8_t> out(8 + header.size() + buffer_bytes, 0);
  const std::uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(n >> (8 * i));
  std::memcpy(out.data() + 8, header.data(), header.size());
  return out;
}

void require_refused(const std::vector<std::uint8_t>& bytes, const std::string& fragment) {
  try {
    (void)SafetensorsFile::parse(bytes);
    FAIL("accepted a file that should be refused (" << fragment << ")");
  } catch (const SafetensorsError& e) {
    INFO(e.what());
    CHECK_THAT(e.what(), Catch::Contains(fragment));
  }
}

}  // namespace

TEST_CASE("safetensors round trip keeps names, shapes, values and metadata", "[safetensors]") {
  const auto bytes = sample_file();
  CHECK(bytes.size() % 4 == 0);
  const std::uint64_t n = bytes[0] | (std::uint64_t{bytes[1]} << 8);
  CHECK((8 + n) % 8 == 0);  // header padded so the buffer is aligned
  const auto f = SafetensorsFile::parse(bytes);
  REQUIRE(f.tensors().size() == 3);
  const auto* a = f.find("a");
  REQUIRE(a != nullptr);
  CHECK(a->dtype == Dtype::f32);
  CHECK(a->shape == std::vector<std::uint64_t>{2, 3});
  CHECK(f.values(*a) == std::vector<double>{1, 2, 3, 4, 5, 6});
  CHECK(f.values(*f.find("b")) == std::vector<double>{-0.5});
  CHECK(f.values(*f.find("empty")).empty());
  CHECK(f.metadata().at("note") == "ünïcode");
  CHECK(f.find("missing") == nullptr);
}

TEST_CASE("safetensors accepts F64 tensors and space-padded headers written by others", "[safetensors]") {
  std::string header = R"({"x":{"dtype":"F64","shape":[2],"data_offsets":[0,16]}})";
  header += "      ";
  auto bytes = raw_file(header, 16);
  const double v[2] = {0.25, -3.5};
  std::memcpy(bytes.data() + 8 + header.size(), v, 16);
  const auto f = SafetensorsFile::parse(bytes);
  CHECK(f.values(*f.find("x")) == std::vector<double>{0.25, -3.5});
  CHECK(f.metadata().empty());
}

TEST_CASE("safetensors refuses malformed headers with a message saying what is wrong", "[safetensors]") {
  auto entry = [](const std::string& fields) { return R"({"w":{)" + fields + "}}"; };
  SECTION("too short for the length") {
    require_refused({1, 2, 3}, "too short");
  }
  SECTION("header length past the end") {
    auto b = raw_file("{}", 0);
    b[0] = 200;
    require_refused(b, "runs past the end");
  }
  SECTION("header length near 2^64 (overflow)") {
    auto b = raw_file("{}", 0);
    for (int i = 0; i < 8; ++i) b[static_cast<std::size_t>(i)] = 0xFF;
    require_refused(b, "exceeds the limit");
  }
  SECTION("not JSON") {
    require_refused(raw_file("{nope", 0), "not valid JSON");
  }
  SECTION("not an object") {
    require_refused(raw_file("[1, 2]", 0), "start with '{'");
  }
  SECTION("nesting bomb") {
    std::string deep = R"({"w":)" + std::string(5000, '[') + std::string(5000, ']') + "}";
    require_refused(raw_file(deep, 0), "nesting deeper");
  }
  SECTION("duplicate tensor names") {
    const std::string h = R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                          R"("w":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})";
    require_refused(raw_file(h, 8), "duplicate key");
  }
  SECTION("unknown dtype") {
    require_refused(raw_file(entry(R"("dtype":"F31","shape":[1],"data_offsets":[0,4])"), 4), "unknown dtype");
  }
  SECTION("negative dimension") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[-1],"data_offsets":[0,4])"), 4),
                    "non-negative integers");
  }
  SECTION("fractional dimension") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[1.5],"data_offsets":[0,4])"), 4),
                    "non-negative integers");
  }
  SECTION("element count overflow") {
    require_refused(
        raw_file(entry(R"("dtype":"F32","shape":[4294967296,4294967296,16],"data_offsets":[0,4])"), 4),
        "overflows");
  }
  SECTION("offsets do not match the shape") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[2],"data_offsets":[0,4])"), 4), "need 8");
  }
  SECTION("end before begin") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[1],"data_offsets":[8,4])"), 8), "end < begin");
  }
  SECTION("gap before the first tensor") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[1],"data_offsets":[4,8])"), 8),
                    "tensor \"w\" starts at byte 4 but the data before it ends at 0: a gap of 4 bytes");
  }
  SECTION("overlapping tensors") {
    const std::string h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                          R"("b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})";
    require_refused(raw_file(h, 8), "tensor \"b\" starts at byte 4, inside tensor \"a\"");
  }
  SECTION("offsets past the buffer (truncated data)") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[4],"data_offsets":[0,16])"), 8), "truncated");
  }
  SECTION("trailing bytes") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[1],"data_offsets":[0,4])"), 12), "trailing");
  }
  SECTION("unknown field") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[1],"data_offsets":[0,4],"x":1)"), 4),
                    "unknown field");
  }
  SECTION("metadata value not a string") {
    require_refused(raw_file(R"({"__metadata__":{"a":1}})", 0), "not a string");
  }
  SECTION("missing data_offsets") {
    require_refused(raw_file(entry(R"("dtype":"F32","shape":[1])"), 4), "data_offsets");
  }
}

TEST_CASE("safetensors refuses every truncation of a valid file", "[safetensors]") {
  const auto bytes = sample_file();
  for (std::size_t len = 0; len < bytes.size(); ++len) {
    std::vector<std::uint8_t> cut(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(len));
    INFO("length " << len);
    CHECK_THROWS_AS(SafetensorsFile::parse(cut), SafetensorsError);
  }
}

TEST_CASE("safetensors survives random bit flips and truncations (bounded fuzz)", "[safetensors]") {
  // A policy-sized valid file; every mutation must either parse or be refused with
  // SafetensorsError/PolicyError, never crash, hang or throw anything else. Bounded to well under 2 s.
  const auto base = SafetensorsFile::load(AERO2_SOURCE_DIR "/tests/data/ppo_sb3_reference.safetensors");
  std::ifstream in(AERO2_SOURCE_DIR "/tests/data/ppo_sb3_reference.safetensors", std::ios::binary);
  const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)),
                                        std::istreambuf_iterator<char>());
  REQUIRE(bytes.size() > 1000);
  const std::uint64_t header_end =
      8 + (bytes[0] | (std::uint64_t{bytes[1]} << 8) | (std::uint64_t{bytes[2]} << 16));
  std::uint64_t x = 0x9E3779B97F4A7C15ULL;
  auto next = [&]() {
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    return x;
  };
  int parsed = 0, refused = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int iter = 0;
       iter < 3000 && std::chrono::steady_clock::now() - start < std::chrono::milliseconds(1500); ++iter) {
    std::vector<std::uint8_t> m = bytes;
    const int flips = 1 + static_cast<int>(next() % 4);
    for (int k = 0; k < flips; ++k) {
      // Mostly in the header (where the structure is), sometimes anywhere.
      const std::uint64_t span = (next() % 4 == 0) ? m.size() : header_end;
      m[next() % span] ^= static_cast<std::uint8_t>(1U << (next() % 8));
    }
    if (next() % 3 == 0) m.resize(next() % m.size());
    try {
      const auto f = SafetensorsFile::parse(m);
      (void)aero2::ctl::PpoPolicy::from_safetensors(f);
      ++parsed;
    } catch (const SafetensorsError&) {
      ++refused;
    } catch (const aero2::ctl::PolicyError&) {
      ++refused;
    }
  }
  INFO("parsed " << parsed << ", refused " << refused);
  CHECK(refused > 100);  // the mutations do reach the validation
  CHECK(parsed + refused > 200);
}

TEST_CASE("safetensors load names the file and refuses non-files", "[safetensors]") {
  const auto dir = std::filesystem::temp_directory_path();
  CHECK_THROWS_WITH(SafetensorsFile::load(dir), Catch::Contains("not a regular file"));
  const auto path = dir / "aero2_test_truncated.safetensors";
  {
    std::ofstream out(path, std::ios::binary);
    out.write("\x10\0\0\0\0\0\0\0{", 9);
  }
  CHECK_THROWS_WITH(SafetensorsFile::load(path),
                    Catch::Contains(path.string()) && Catch::Contains("truncated"));
  std::filesystem::remove(path);
}

TEST_CASE("safetensors writer refuses inconsistent tensors", "[safetensors]") {
  CHECK_THROWS_AS(aero2::ctl::encode_safetensors({{"a", {2}, {1.0F}}}, {}), SafetensorsError);
  CHECK_THROWS_AS(aero2::ctl::encode_safetensors({{"a", {1}, {1.0F}}, {"a", {1}, {2.0F}}}, {}),
                  SafetensorsError);
  CHECK_THROWS_AS(aero2::ctl::encode_safetensors({{"__metadata__", {1}, {1.0F}}}, {}), SafetensorsError);
}
