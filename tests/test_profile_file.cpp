// Reference profiles from files (system/src/profile_file.cpp, docs/evaluation.md "Reference profiles from
// files"): the formats, how segments join, and every malformed case refused with file:line (its file kept in
// tests/data/profiles/).
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/eval/tracking_limit.hpp"
#include "aero2/system/profile_file.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::filesystem::path kData = std::filesystem::path(AERO2_SOURCE_DIR) / "tests/data/profiles";

config::ProfileBounds bounds58() {
  return {-58.0 * kDeg, 58.0 * kDeg, "safety.envelope_deg [-58, 58]"};
}

std::string refusal(const std::filesystem::path& file, const config::ProfileBounds& b = bounds58()) {
  try {
    (void)config::load_profile_file(file, b);
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "(loaded)";
}

std::filesystem::path temp_file(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / "aero2-test-profiles";
  std::filesystem::create_directories(dir);
  return dir / name;
}

}  // namespace

TEST_CASE("YAML segments join end to start and follow their formulas", "[profile][config]") {
  const auto p = config::load_profile_string(R"(description: every type once
segments:
  - {type: hold, duration_s: 1}
  - {type: ramp, duration_s: 2, rate_deg_s: 10}
  - {type: sine, duration_s: 4, amplitude_deg: 5, frequency_hz: 0.25}
  - {type: step, duration_s: 1, to_deg: -10}
  - {type: ramp, duration_s: 1, to_deg: 0}
  - {type: chirp, duration_s: 10, amplitude_deg: 10, f0_hz: 0.1, f1_hz: 1, sweep: exponential}
  - {type: hold, duration_s: 1, from_deg: 3}
)",
                                             "joins.yaml", bounds58());
  CHECK(p.name() == "joins");
  CHECK_FALSE(p.piecewise_constant());
  CHECK(p.duration_s() == Approx(20.0));
  CHECK(p.value_at(0.5) == 0.0);
  CHECK(p.value_at(2.0) / kDeg == Approx(10.0));                      // the ramp from 0 at 10 °/s
  CHECK(p.value_at(3.0) / kDeg == Approx(20.0));                      // the sine starts where the ramp ended
  CHECK(p.value_at(4.0) / kDeg == Approx(25.0));                      // … a quarter period later: the crest
  CHECK(p.value_at(7.0 - 1e-9) / kDeg == Approx(20.0).margin(1e-6));  // one whole period: back to 20°
  CHECK(p.value_at(7.5) / kDeg == Approx(-10.0));                     // the step
  CHECK(p.value_at(8.5) / kDeg == Approx(-5.0));                      // the ramp from −10 to 0
  CHECK(p.value_at(9.0) / kDeg == Approx(0.0).margin(1e-12));         // the chirp starts at the ramp's end
  const double chirp_end = p.segments()[5].end_value();
  CHECK(p.value_at(19.5) / kDeg == Approx(3.0));  // from_deg: a jump
  CHECK(std::abs(chirp_end) <= 10.0 * kDeg);
}

TEST_CASE("A sampled CSV is linearly interpolated between its samples", "[profile][config]") {
  const auto p = config::load_profile_string(
      "# a recorded trajectory\nt_s, r_deg\n0, 0\n0.5, 10\n\n2.5, -10\n3, -10\n", "rec.csv", bounds58());
  CHECK(p.name() == "rec");
  CHECK(p.duration_s() == Approx(3.0));
  CHECK(p.value_at(0.25) / kDeg == Approx(5.0));
  CHECK(p.value_at(1.5) / kDeg == Approx(0.0).margin(1e-12));
  CHECK(p.value_at(2.75) / kDeg == Approx(-10.0));
  CHECK(p.value_at(10.0) / kDeg == Approx(-10.0));
}

TEST_CASE("The pitch bounds are the safety envelope, or the trip with the filter off", "[profile][config]") {
  const auto sim = config::load_system_config(std::filesystem::path(AERO2_SOURCE_DIR) / "configs/sim.yaml");
  const auto b = config::profile_bounds(sim);
  CHECK(b.min_rad / kDeg == Approx(-58.0));
  CHECK(b.max_rad / kDeg == Approx(58.0));
  CHECK(b.source == "safety.envelope_deg [-58, 58]");
  auto off = sim;
  off.loop.safety.enabled = false;
  CHECK(config::profile_bounds(off).max_rad / kDeg == Approx(60.0));
  // 59° is past the envelope but inside the trip.
  const auto file = kData / "csv_beyond_envelope.csv";
  CHECK(refusal(file, b).find("beyond the pitch bounds safety.envelope_deg") != std::string::npos);
  CHECK(refusal(file, config::profile_bounds(off)) == "(loaded)");
}

TEST_CASE("Every malformed profile file is refused with its file and line", "[profile][config]") {
  struct Case {
    const char* file;
    const char* where;  // ":line" (and ":column: key" in YAML)
    const char* why;
  };
  const Case cases[] = {
      {"csv_time_not_increasing.csv", ":5: ", "time not increasing"},
      {"csv_time_repeated.csv", ":4: ", "time not increasing"},
      {"csv_nan.csv", ":3: ", "r_deg: expected a finite number, got 'nan'"},
      {"csv_inf.csv", ":3: ", "r_deg: expected a finite number, got 'inf'"},
      {"csv_beyond_envelope.csv", ":4: ", "59 deg is beyond the pitch bounds"},
      {"csv_too_long.csv", ":3: ", "beyond the 600 s a run holds"},
      {"csv_empty.csv", ":1: ", "empty"},
      {"csv_header_only.csv", ":2: ", "needs at least two samples"},
      {"csv_no_header.csv", ":1: ", "expected the header 't_s,r_deg'"},
      {"csv_first_time_not_zero.csv", ":2: ", "the first sample must be at 0 s"},
      {"csv_three_fields.csv", ":3: ", "expected two fields"},
      {"csv_not_a_number.csv", ":3: ", "expected a finite number, got 'five'"},
      {"csv_binary.csv", ":3: ", "not text"},
      {"yaml_unknown_type.yaml", ":3:", "segments[1].type: must be one of hold, step, ramp, sine, chirp"},
      {"yaml_negative_duration.yaml", ":3:", "segments[1].duration_s: must be > 0, got -4"},
      {"yaml_chirp_f1_zero.yaml", ":3:", "segments[1].f1_hz: must be > 0, got 0"},
      {"yaml_beyond_envelope.yaml", ":4:", "segments[1]: reaches 60 deg, beyond the pitch bounds"},
      {"yaml_empty.yaml", ":", "missing required key 'segments'"},
      {"yaml_no_segments.yaml", ":2:", "segments: expected a non-empty list"},
      {"yaml_unknown_key.yaml", ":3:", "segments[1].amplitude_deg: unknown key"},
      {"yaml_nan.yaml", ":2:", "segments[0].amplitude_deg: expected a finite number"},
      {"yaml_too_long.yaml", ":3:", "segments[1].duration_s: the profile would last 700 s"},
      {"yaml_ramp_to_and_rate.yaml", ":2:", "a ramp needs one of to_deg and rate_deg_s"},
      {"yaml_segment_not_mapping.yaml", ":3:", "segments[1]: expected a mapping, got '5'"},
      {"yaml_missing_duration.yaml", ":2:", "missing required key 'duration_s'"},
      {"yaml_deep.yaml", ":3:", "nested deeper than"},
  };
  for (const auto& c : cases) {
    const std::string message = refusal(kData / c.file);
    INFO(c.file << ": " << message);
    CHECK(message.rfind((kData / c.file).string() + c.where, 0) == 0);
    CHECK(message.find(c.why) != std::string::npos);
  }
}

TEST_CASE("Hostile profile files are refused without reading them whole", "[profile][config]") {
  // Beyond the preallocated profile: kMaxSegments + 2 samples (a 4-MB file, written here, not kept).
  const auto many = temp_file("too_many_samples.csv");
  {
    std::ofstream out(many);
    out << "t_s,r_deg\n";
    for (std::size_t i = 0; i < rt::ReferenceProfile::kMaxSegments + 2; ++i) out << i * 0.001 << ",0\n";
  }
  const std::string m = refusal(many);
  CHECK(m.rfind(many.string() + ":300003: more than 300001 samples", 0) == 0);
  // Larger than any profile file: refused by its size, unread (a sparse file).
  const auto huge = temp_file("huge.csv");
  { std::ofstream out(huge); }
  std::filesystem::resize_file(huge, config::kMaxProfileFileBytes + 1);
  CHECK(refusal(huge).find("bytes, more than a profile file may have") != std::string::npos);
  // Not a profile file, a folder, a name that is no profile name.
  CHECK(refusal(kData / "README").find("not a profile file") != std::string::npos);
  CHECK(refusal(kData).find("not a profile file") != std::string::npos);
  CHECK_THROWS_WITH(config::load_profile_string("t_s,r_deg\n0,0\n1,0\n", "bad name.csv", bounds58()),
                    Catch::Contains("'bad name' is not a profile name"));
  for (const char* name : {"", ".hidden", "a/b", "..", "../x", "x y", "é"}) {
    INFO(name);
    CHECK_FALSE(config::valid_profile_name(name));
  }
  CHECK(config::valid_profile_name("sine_0.25hz"));
  CHECK(config::valid_profile_name("chirp_0.05-1hz"));
  std::filesystem::remove(many);
  std::filesystem::remove(huge);
}

TEST_CASE("A profile folder loads its files in name order and refuses a name twice", "[profile][config]") {
  const auto dir = std::filesystem::temp_directory_path() / "aero2-test-profile-folder";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "b.csv") << "t_s,r_deg\n0,0\n1,5\n";
  std::ofstream(dir / "a.yaml") << "segments:\n  - {type: step, duration_s: 2, to_deg: 5}\n";
  std::ofstream(dir / "README.md") << "not a profile\n";
  const auto all = config::load_profile_folder(dir, bounds58());
  REQUIRE(all.size() == 2);
  CHECK(all[0].name() == "a");
  CHECK(all[1].name() == "b");
  std::ofstream(dir / "a.csv") << "t_s,r_deg\n0,0\n1,5\n";
  CHECK_THROWS_WITH(config::load_profile_folder(dir, bounds58()),
                    Catch::Contains("the profile name 'a' is also"));
  std::filesystem::remove_all(dir);
  CHECK_THROWS_WITH(config::load_profile_folder(dir, bounds58()), Catch::Contains("not a folder"));
}

TEST_CASE("The reference set of configs/references loads, from rest at 0 deg, 40 to 80 s each",
          "[profile][config]") {
  const auto sim = config::load_system_config(std::filesystem::path(AERO2_SOURCE_DIR) / "configs/sim.yaml");
  const auto all = config::load_profile_folder(std::filesystem::path(AERO2_SOURCE_DIR) / "configs/references",
                                               config::profile_bounds(sim));
  REQUIRE(all.size() == 11);
  for (const auto& p : all) {
    INFO(p.name());
    CHECK(p.value_at(0.0) == 0.0);
    CHECK(p.duration_s() >= 40.0);
    CHECK(p.duration_s() <= 80.0);
    CHECK(std::abs(p.value_at(p.duration_s())) < 1e-3 * kDeg);  // back at 0° at the end
    double peak = 0.0;
    for (double t = 0.0; t <= p.duration_s(); t += 0.002) peak = std::max(peak, std::abs(p.value_at(t)));
    CHECK(peak <= 40.0 * kDeg + 1e-12);
    CHECK(peak >= 10.0 * kDeg - 1e-9);
    // The random steps are steps with holds long enough for the no-preview limit (3-6 s).
    if (p.name().rfind("random_steps", 0) == 0) {
      REQUIRE(p.piecewise_constant());
      const auto limit = eval::tracking_limit(sim.sim.plant, sim.loop.voltage_limit, p);
      CHECK(limit.transitions.size() == p.set_point_changes().size());
      for (const auto& c : p.set_point_changes()) CHECK(c.hold_s >= 3.0);
    } else {
      CHECK_FALSE(p.piecewise_constant());
    }
  }
}
