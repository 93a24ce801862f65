// Reference profiles from files (docs/evaluation.md, "Reference profiles from files"): YAML segment files
// (hold, step, ramp, sine, chirp) and sampled `t_s, r_deg` CSV files, read strictly. Every problem is a
// config::ConfigError naming the file and line (and the key in YAML), found before anything runs: time not
// increasing, a non-finite number, a value beyond the pitch bounds, more than the preallocated profile holds
// (rt::ReferenceProfile::kMaxSegments segments, kMaxDurationS seconds), an empty file, an unknown segment
// type, a non-positive duration, a chirp frequency ≤ 0, a file too large or not text.
//
// Not real-time safe (reads files, allocates): profiles are loaded before the loop runs.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "aero2/rt/reference_profile.hpp"

namespace aero2::config {

struct SystemConfig;

// The pitch range a reference must stay in, and where it comes from (named in the error).
struct ProfileBounds {
  double min_rad = -1.0;
  double max_rad = 1.0;
  std::string source;  // e.g. "safety.envelope_deg [-58, 58]"
};

// The safety filter's envelope when the filter is on (a reference beyond it can never be reached: the filter
// brakes the beam at its edge), else the loop's trip (loop.pitch_limit_deg, and on the Aero 2 backend its
// own pitch limit when tighter): beyond it the loop faults.
ProfileBounds profile_bounds(const SystemConfig& config);

// Files larger than this are refused unread (a CSV of kMaxSegments samples is about 8 MB).
inline constexpr std::size_t kMaxProfileFileBytes = 32u << 20;

// Whether `name` can name a profile: 1–64 characters of [A-Za-z0-9_.+-], not starting with '.' (so never a
// path, "..", or a hidden file).
bool valid_profile_name(std::string_view name);

// Loads one file: .yaml / .yml (segments) or .csv (samples). The profile's name is the file's stem
// (configs/references/sine_0.25hz.yaml is "sine_0.25hz"), which must be a valid_profile_name().
rt::ReferenceProfile load_profile_file(const std::filesystem::path& file, const ProfileBounds& bounds);
// The same from text, for tests (`pretend_file` names it in errors and gives the name and the format).
rt::ReferenceProfile load_profile_string(std::string_view text, const std::filesystem::path& pretend_file,
                                         const ProfileBounds& bounds);

// The profile names of a folder's .yaml, .yml and .csv files (their stems), sorted, without reading them.
// ConfigError for a folder that cannot be listed.
std::vector<std::string> profile_file_names(const std::filesystem::path& folder);

// Every .yaml, .yml and .csv file of a folder, in name order; ConfigError for the first bad one, a missing or
// unreadable folder, two files with one name (a.yaml and a.csv), or more than kMaxProfileFiles files.
inline constexpr std::size_t kMaxProfileFiles = 256;
std::vector<rt::ReferenceProfile> load_profile_folder(const std::filesystem::path& folder,
                                                      const ProfileBounds& bounds);

// The profiles aero2d preallocates: the built-in ones (rt::paper_profiles()), then every file of
// daemon.profile_dir, held also to ±control_socket.max_reference_deg (a file may not send the beam where a
// client's set_reference could not). ConfigError for a bad file or one named like a built-in profile.
std::vector<rt::ReferenceProfile> daemon_profiles(const SystemConfig& config);

}  // namespace aero2::config
