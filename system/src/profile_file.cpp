#include "aero2/system/profile_file.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <numbers>
#include <sstream>

#include "aero2/config/config_node.hpp"
#include "aero2/rt/paper_profiles.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::config {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kTwoPi = 2.0 * std::numbers::pi;
// Above this a reference is nothing the beam (a pendulum near 0.14 Hz) or a 100-ms controller can follow.
constexpr double kMaxFrequencyHz = 10.0;

std::string num(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.6g", v);
  return text;
}

// The range of sin over [p0, p1] (p0 ≤ p1): ±1 where a crest or trough lies inside, else the ends.
void sin_range(double p0, double p1, double& lo, double& hi) {
  const auto contains = [&](double at) {  // some at + 2πk in [p0, p1]
    return std::ceil((p0 - at) / kTwoPi) <= std::floor((p1 - at) / kTwoPi);
  };
  hi = contains(std::numbers::pi / 2.0) ? 1.0 : std::max(std::sin(p0), std::sin(p1));
  lo = contains(-std::numbers::pi / 2.0) ? -1.0 : std::min(std::sin(p0), std::sin(p1));
}

// The least and the largest value a segment takes over [0, T].
void segment_range(const rt::ReferenceSegment& s, double& lo, double& hi) {
  using K = rt::SegmentKind;
  if (s.kind == K::hold) {
    lo = hi = s.reference_rad;
    return;
  }
  if (s.kind == K::ramp) {
    lo = std::min(s.reference_rad, s.end_rad);
    hi = std::max(s.reference_rad, s.end_rad);
    return;
  }
  // The phase of a sine or chirp grows monotonically (its frequencies are > 0): its ends bound it.
  double phase_end = kTwoPi * s.f0_hz * s.duration_s;
  if (s.kind == K::chirp_linear) phase_end = kTwoPi * s.duration_s * 0.5 * (s.f0_hz + s.f1_hz);
  if (s.kind == K::chirp_exponential && s.f1_hz != s.f0_hz)
    phase_end = kTwoPi * s.duration_s * (s.f1_hz - s.f0_hz) / std::log(s.f1_hz / s.f0_hz);
  double sl = 0.0, sh = 0.0;
  sin_range(s.phase_rad, s.phase_rad + phase_end, sl, sh);
  const double a = s.amplitude_rad;
  lo = s.reference_rad + std::min(a * sl, a * sh);
  hi = s.reference_rad + std::max(a * sl, a * sh);
}

// A required number that must be > 0 (a missing key is "missing", not "0").
double required_positive(const ConfigNode& node, std::string_view key) {
  const double v = node.number(key);
  if (!(v > 0.0)) node.fail(key, "must be > 0, got " + num(v));
  return v;
}

std::string bounds_text(const ProfileBounds& b) {
  return "the pitch bounds " + b.source;
}

std::string read_bounded(const std::filesystem::path& file) {
  std::error_code ec;
  if (std::filesystem::is_directory(file, ec))
    throw ConfigError(file.string() + ": a folder, not a profile file");
  const auto size = std::filesystem::file_size(file, ec);
  if (ec) throw ConfigError(file.string() + ": cannot read profile file (" + ec.message() + ")");
  if (size > kMaxProfileFileBytes) {
    throw ConfigError(file.string() + ": " + std::to_string(size) +
                      " bytes, more than a profile file may have (" + std::to_string(kMaxProfileFileBytes) +
                      ")");
  }
  std::ifstream in(file, std::ios::binary);
  if (!in) throw ConfigError(file.string() + ": cannot read profile file");
  std::string text(static_cast<std::size_t>(size), '\0');
  in.read(text.data(), static_cast<std::streamsize>(size));
  text.resize(static_cast<std::size_t>(in.gcount()));
  return text;
}

// --- YAML segments -----------------------------------------------------------------------------------------

rt::ReferenceProfile parse_yaml(std::string_view text, const std::filesystem::path& file,
                                const std::string& name, const ProfileBounds& bounds) {
  const ConfigDocument doc = ConfigDocument::load_string(text, file);
  const ConfigNode root = doc.root();
  (void)root.string("description", "");
  std::vector<rt::ReferenceSegment> segments;
  double at = 0.0;  // where the previous segment ended: the profile starts at rest at 0°
  double total = 0.0;
  for (const ConfigNode& node : root.mappings("segments")) {
    const std::string type = node.choice("type", "", {"hold", "step", "ramp", "sine", "chirp"});
    const double duration = required_positive(node, "duration_s");
    const double from = node.number("from_deg", at / kDeg) * kDeg;
    rt::ReferenceSegment s;
    if (type == "hold") {
      s = rt::ReferenceSegment::hold(duration, from);
    } else if (type == "step") {
      s = rt::ReferenceSegment::hold(duration, node.number("to_deg") * kDeg);
    } else if (type == "ramp") {
      if (node.has("to_deg") == node.has("rate_deg_s"))
        node.fail_here("a ramp needs one of to_deg and rate_deg_s");
      const double to = node.has("to_deg") ? node.number("to_deg") * kDeg
                                           : from + node.number("rate_deg_s") * kDeg * duration;
      s = rt::ReferenceSegment::ramp(duration, from, to);
    } else {
      const double amplitude = node.number("amplitude_deg") * kDeg;
      const double phase = node.number("phase_deg", 0.0) * kDeg;
      if (type == "sine") {
        const double f = required_positive(node, "frequency_hz");
        if (f > kMaxFrequencyHz) node.fail("frequency_hz", "must be at most " + num(kMaxFrequencyHz) + " Hz");
        s = rt::ReferenceSegment::sine(duration, from, amplitude, f, phase);
      } else {
        const double f0 = required_positive(node, "f0_hz");
        const double f1 = required_positive(node, "f1_hz");
        for (const auto& [key, f] : {std::pair{"f0_hz", f0}, std::pair{"f1_hz", f1}})
          if (f > kMaxFrequencyHz) node.fail(key, "must be at most " + num(kMaxFrequencyHz) + " Hz");
        const bool exponential = node.choice("sweep", "linear", {"linear", "exponential"}) == "exponential";
        s = rt::ReferenceSegment::chirp(duration, from, amplitude, f0, f1, exponential, phase);
      }
    }
    total += duration;
    if (total > rt::ReferenceProfile::kMaxDurationS) {
      node.fail("duration_s", "the profile would last " + num(total) + " s, longer than the " +
                                  num(rt::ReferenceProfile::kMaxDurationS) + " s a run holds");
    }
    double lo = 0.0, hi = 0.0;
    segment_range(s, lo, hi);
    if (lo < bounds.min_rad || hi > bounds.max_rad) {
      node.fail_here("reaches " + num((lo < bounds.min_rad ? lo : hi) / kDeg) + " deg, beyond " +
                     bounds_text(bounds));
    }
    segments.push_back(s);
    at = s.end_value();
  }
  doc.reject_unknown_keys();
  return rt::ReferenceProfile(name, std::move(segments));
}

// --- CSV samples -------------------------------------------------------------------------------------------

std::string_view trim(std::string_view s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string_view::npos) return {};
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

rt::ReferenceProfile parse_csv(std::string_view text, const std::filesystem::path& file,
                               const std::string& name, const ProfileBounds& bounds) {
  const auto fail = [&](std::size_t line, const std::string& message) {
    throw ConfigError(file.string() + ":" + std::to_string(line) + ": " + message);
  };
  std::vector<double> t_s;
  std::vector<double> r_rad;
  bool header = false;
  std::size_t line = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    ++line;
    const std::size_t nl = std::min(text.find('\n', pos), text.size());
    const std::string_view raw = text.substr(pos, nl - pos);
    pos = nl + 1;
    for (const char c : raw) {
      const auto u = static_cast<unsigned char>(c);
      if ((u < 0x20 && c != '\t' && c != '\r') || u == 0x7F)
        fail(line, "not text (a control byte): not a CSV file");
    }
    const std::string_view l = trim(raw);
    if (l.empty() || l.front() == '#') continue;  // blank lines and comments
    const auto comma = l.find(',');
    const std::string_view a = trim(l.substr(0, comma));
    const std::string_view b =
        comma == std::string_view::npos ? std::string_view{} : trim(l.substr(comma + 1));
    if (!header) {
      if (a != "t_s" || b != "r_deg")
        fail(line, "expected the header 't_s,r_deg' (time in seconds, reference in degrees)");
      header = true;
      continue;
    }
    if (comma == std::string_view::npos || b.find(',') != std::string_view::npos)
      fail(line, "expected two fields 't_s,r_deg'");
    double v[2] = {0.0, 0.0};
    const std::string_view fields[2] = {a, b};
    for (int k = 0; k < 2; ++k) {
      const auto* first = fields[k].data();
      const auto* last = first + fields[k].size();
      const auto [end, ec] = std::from_chars(first, last, v[k]);
      if (fields[k].empty() || ec != std::errc{} || end != last || !std::isfinite(v[k])) {
        fail(line, std::string(k == 0 ? "t_s" : "r_deg") + ": expected a finite number, got '" +
                       std::string(fields[k].substr(0, 40)) + "'");
      }
    }
    if (t_s.empty() && v[0] != 0.0) fail(line, "t_s: the first sample must be at 0 s, got " + std::string(a));
    if (!t_s.empty() && !(v[0] > t_s.back()))
      fail(line, "t_s: time not increasing (" + std::string(a) + " after " + num(t_s.back()) + ")");
    if (v[0] > rt::ReferenceProfile::kMaxDurationS)
      fail(line, "t_s: beyond the " + num(rt::ReferenceProfile::kMaxDurationS) + " s a run holds");
    const double r = v[1] * kDeg;
    if (r < bounds.min_rad || r > bounds.max_rad)
      fail(line, "r_deg: " + std::string(b) + " deg is beyond " + bounds_text(bounds));
    if (t_s.size() > rt::ReferenceProfile::kMaxSegments) {
      fail(line, "more than " + std::to_string(rt::ReferenceProfile::kMaxSegments + 1) +
                     " samples, more than a profile holds");
    }
    t_s.push_back(v[0]);
    r_rad.push_back(r);
  }
  if (!header) fail(std::max<std::size_t>(line, 1), "empty: expected the header 't_s,r_deg' and samples");
  if (t_s.size() < 2) fail(line, "needs at least two samples (the profile interpolates between them)");
  std::vector<rt::ReferenceSegment> segments;
  segments.reserve(t_s.size() - 1);
  for (std::size_t i = 0; i + 1 < t_s.size(); ++i) {
    const double d = t_s[i + 1] - t_s[i];
    segments.push_back(r_rad[i] == r_rad[i + 1] ? rt::ReferenceSegment::hold(d, r_rad[i])
                                                : rt::ReferenceSegment::ramp(d, r_rad[i], r_rad[i + 1]));
  }
  return rt::ReferenceProfile(name, std::move(segments));
}

}  // namespace

ProfileBounds profile_bounds(const SystemConfig& config) {
  ProfileBounds b;
  char text[96];
  if (config.loop.safety.enabled) {
    b.min_rad = config.loop.safety.envelope_min_rad;
    b.max_rad = config.loop.safety.envelope_max_rad;
    std::snprintf(text, sizeof text, "safety.envelope_deg [%g, %g]", b.min_rad / kDeg, b.max_rad / kDeg);
  } else {
    double trip = config.loop.pitch_limit_rad;
    const char* key = "loop.pitch_limit_deg";
    if (config.backend == "aero2" && config.aero2.pitch_limit_rad < trip) {
      trip = config.aero2.pitch_limit_rad;
      key = "aero2.pitch_limit_deg";
    }
    b.min_rad = -trip;
    b.max_rad = trip;
    std::snprintf(text, sizeof text, "%s ±%g (the safety filter is off)", key, trip / kDeg);
  }
  b.source = text;
  return b;
}

bool valid_profile_name(std::string_view name) {
  if (name.empty() || name.size() > 64 || name.front() == '.') return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '.' || c == '+' || c == '-';
  });
}

rt::ReferenceProfile load_profile_string(std::string_view text, const std::filesystem::path& pretend_file,
                                         const ProfileBounds& bounds) {
  const std::string name = pretend_file.stem().string();
  if (!valid_profile_name(name)) {
    throw ConfigError(pretend_file.string() + ": '" + name +
                      "' is not a profile name (1 to 64 of A-Z a-z 0-9 _ . + -, not starting with '.')");
  }
  const std::string ext = pretend_file.extension().string();
  try {
    if (ext == ".csv") return parse_csv(text, pretend_file, name, bounds);
    if (ext == ".yaml" || ext == ".yml") return parse_yaml(text, pretend_file, name, bounds);
  } catch (const std::invalid_argument& e) {  // the profile's own checks, after the loader's
    throw ConfigError(pretend_file.string() + ": " + e.what());
  }
  throw ConfigError(pretend_file.string() + ": not a profile file (expected .yaml, .yml or .csv)");
}

rt::ReferenceProfile load_profile_file(const std::filesystem::path& file, const ProfileBounds& bounds) {
  const std::string ext = file.extension().string();
  if (ext != ".csv" && ext != ".yaml" && ext != ".yml")
    throw ConfigError(file.string() + ": not a profile file (expected .yaml, .yml or .csv)");
  return load_profile_string(read_bounded(file), file, bounds);
}

namespace {

// The profile files of a folder, sorted (a README beside them is not one).
std::vector<std::filesystem::path> profile_files(const std::filesystem::path& folder) {
  std::error_code ec;
  if (!std::filesystem::is_directory(folder, ec))
    throw ConfigError(folder.string() + ": not a folder (the profile folder)");
  std::vector<std::filesystem::path> files;
  for (std::filesystem::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    const auto ext = it->path().extension().string();
    if (ext != ".csv" && ext != ".yaml" && ext != ".yml") continue;
    files.push_back(it->path());
    if (files.size() > kMaxProfileFiles) {
      throw ConfigError(folder.string() + ": more than " + std::to_string(kMaxProfileFiles) +
                        " profile files");
    }
  }
  if (ec) throw ConfigError(folder.string() + ": cannot list the profile folder (" + ec.message() + ")");
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

std::vector<std::string> profile_file_names(const std::filesystem::path& folder) {
  std::vector<std::string> out;
  for (const auto& f : profile_files(folder)) out.push_back(f.stem().string());
  return out;
}

std::vector<rt::ReferenceProfile> load_profile_folder(const std::filesystem::path& folder,
                                                      const ProfileBounds& bounds) {
  const auto files = profile_files(folder);
  std::vector<rt::ReferenceProfile> out;
  std::map<std::string, std::filesystem::path> seen;
  for (const auto& f : files) {
    const auto [it, fresh] = seen.emplace(f.stem().string(), f);
    if (!fresh)
      throw ConfigError(f.string() + ": the profile name '" + f.stem().string() + "' is also " +
                        it->second.string());
    out.push_back(load_profile_file(f, bounds));
  }
  return out;
}

std::vector<rt::ReferenceProfile> daemon_profiles(const SystemConfig& config) {
  auto profiles = rt::paper_profiles();
  const auto& dir = config.daemon.profile_dir;
  if (dir.empty()) return profiles;
  ProfileBounds bounds = profile_bounds(config);
  const double cap = config.daemon.control_socket.max_reference_deg * kDeg;
  if (cap < bounds.max_rad || -cap > bounds.min_rad) {
    bounds.min_rad = std::max(bounds.min_rad, -cap);
    bounds.max_rad = std::min(bounds.max_rad, cap);
    bounds.source += " and control_socket.max_reference_deg ±" + num(cap / kDeg);
  }
  const std::size_t builtin = profiles.size();
  for (auto& p : load_profile_folder(dir, bounds)) {
    for (std::size_t i = 0; i < builtin; ++i) {
      if (profiles[i].name() == p.name())
        throw ConfigError((dir / p.name()).string() + ".*: '" + p.name() + "' is a built-in profile's name");
    }
    profiles.push_back(std::move(p));
  }
  return profiles;
}

}  // namespace aero2::config
