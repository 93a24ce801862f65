#include "aero2/hal/aero2_params.hpp"

#include <cctype>
#include <numbers>

namespace aero2::hal {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// A 16-bit USB id written the way lsusb prints it: hex digits, "0x" optional ("11f5", "0x11f5").
std::uint16_t usb_hex(const config::ConfigNode& node, std::string_view key) {
  std::string text = node.string(key);
  std::string digits = text;
  if (digits.size() > 2 && digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'X'))
    digits = digits.substr(2);
  bool ok = !digits.empty() && digits.size() <= 4;
  unsigned value = 0;
  for (char ch : digits) {
    if (std::isxdigit(static_cast<unsigned char>(ch)) == 0) {
      ok = false;
      break;
    }
    value = value * 16 + static_cast<unsigned>(std::isdigit(static_cast<unsigned char>(ch)) != 0
                                                   ? ch - '0'
                                                   : std::tolower(static_cast<unsigned char>(ch)) - 'a' + 10);
  }
  if (!ok) node.fail(key, "expected 4 hex digits as lsusb prints them (e.g. \"11f5\"), got '" + text + "'");
  return static_cast<std::uint16_t>(value);
}

LedColour colour(const config::ConfigNode& node, std::string_view key, const LedColour& fallback) {
  const auto v = node.numbers(key, {fallback[0], fallback[1], fallback[2]}, 3);
  for (double c : v) {
    if (!(c >= 0.0 && c <= 1.0)) node.fail(key, "each of red, green, blue must be within 0..1");
  }
  return {v[0], v[1], v[2]};
}

// "+x", "-z", ...: an accelerometer axis (other 4000 + index) with its sign.
AccelAxis accel_axis(const config::ConfigNode& node, std::string_view key, const AccelAxis& fallback) {
  static const char* const kNames[] = {"+x", "+y", "+z", "-x", "-y", "-z"};
  const std::string f = std::string(fallback.sign > 0 ? "+" : "-") + static_cast<char>('x' + fallback.index);
  const std::string v =
      node.choice(key, f, {kNames[0], kNames[1], kNames[2], kNames[3], kNames[4], kNames[5]});
  return {v[1] - 'x', v[0] == '+' ? 1 : -1};
}

}  // namespace

Aero2Params parse_aero2(const config::ConfigNode& node, bool selected, double base_period_s) {
  Aero2Params p;
  const std::string library = node.string("library", p.library);
  if (library.empty()) node.fail("library", "must name libhil (a file name or a path)");
  if (library.find('/') != std::string::npos) {
    // Not file(must_exist): a missing libhil is reported at configure time with how to install the SDK.
    std::filesystem::path path(library);
    if (path.is_relative()) path = node.file_path().parent_path() / path;
    p.library = path.lexically_normal().string();
  } else {
    p.library = library;
  }
  p.identifier = node.string("identifier", p.identifier);
  if (p.identifier.empty()) node.fail("identifier", "must not be empty (\"0\" is the first Aero 2)");
  p.pitch_counts_per_rev =
      static_cast<int>(node.integer_in("pitch_counts_per_rev", p.pitch_counts_per_rev, 16, 1 << 24));
  p.watchdog_timeout_s =
      node.number_in("watchdog_timeout_ms", p.watchdog_timeout_s * 1e3, 1.0, 2000.0) * 1e-3;
  if (p.watchdog_timeout_s < 2.0 * base_period_s) {
    node.fail("watchdog_timeout_ms",
              "must be at least two base periods (loop.base_period_ms), or every tick trips");
  }
  p.clock_buffer_samples =
      static_cast<int>(node.integer_in("clock_buffer_samples", p.clock_buffer_samples, 1, 1000));
  p.pitch_limit_rad = node.number_in("pitch_limit_deg", p.pitch_limit_rad / kDeg, 1.0, 90.0) * kDeg;

  const config::ConfigNode current = node.child_or_empty("current");
  p.current_continuous_a = current.number_in("continuous_a", p.current_continuous_a, 0.01, 5.0);
  p.current_peak_a = current.number_in("peak_a", p.current_peak_a, 0.01, 10.0);
  p.current_time_constant_s = current.number_in("time_constant_s", p.current_time_constant_s, 0.01, 600.0);
  p.current_peak_time_constant_s =
      current.number_in("peak_time_constant_ms", p.current_peak_time_constant_s * 1e3, 0.0, 1000.0) * 1e-3;
  if (p.current_peak_a < p.current_continuous_a) {
    current.fail("peak_a", "the peak limit must not be below the continuous limit");
  }

  const config::ConfigNode rate = node.child_or_empty("rate_check");
  p.rate_check_tolerance_rad =
      rate.number_in("tolerance_deg", p.rate_check_tolerance_rad / kDeg, 0.0, 90.0) * kDeg;
  p.rate_check_time_constant_s = rate.number_in("time_constant_s", p.rate_check_time_constant_s, 0.01, 60.0);
  p.rate_check_lag_s = rate.number_in("lag_ms", p.rate_check_lag_s * 1e3, 0.0, 100.0) * 1e-3;

  const config::ConfigNode level = node.child_or_empty("level");
  p.level_max_rad = level.number_in("max_deg", p.level_max_rad / kDeg, 0.0, 45.0) * kDeg;
  p.level_along = accel_axis(level, "along", p.level_along);
  p.level_vertical = accel_axis(level, "vertical", p.level_vertical);
  if (p.level_along.index == p.level_vertical.index)
    level.fail("vertical", "must be another accelerometer axis than level.along");
  p.level_samples = static_cast<int>(level.integer_in("samples", p.level_samples, 1, 1000));

  const std::string mode = node.choice("one_dof_mode", "opposed", {"opposed", "motor0_only"});
  p.motor_mode = mode == "opposed" ? MotorMode::opposed : MotorMode::motor0_only;

  const config::ConfigNode usb = node.child_or_empty("usb");
  p.usb_check = usb.boolean("check", p.usb_check);
  if (usb.has("vid") || (selected && p.usb_check)) p.usb.vendor = usb_hex(usb, "vid");
  if (usb.has("pid") || (selected && p.usb_check)) p.usb.product = usb_hex(usb, "pid");

  const config::ConfigNode led = node.child_or_empty("led");
  p.led_armed = colour(led, "armed", p.led_armed);
  p.led_running = colour(led, "running", p.led_running);
  p.led_fault = colour(led, "fault", p.led_fault);
  return p;
}

}  // namespace aero2::hal
