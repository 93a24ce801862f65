// Numbers for the text outputs (CSV recording, telemetry JSON) with a bounded width.
//
// "%.4f" of 1e308 prints 314 characters: a few such values overflowed the telemetry datagram (the sample was
// not sent) and made CSV lines kilobytes long. Magnitudes from 1e12 on are printed in exponent form instead,
// so every number takes at most 32 characters whatever a faulting controller or sensor produced.
// Real-time safe (snprintf into the caller's buffer, no allocation), though only non-RT threads call it.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdio>

namespace aero2::daemon {

inline constexpr std::size_t kBoundedNumberChars = 32;

// Writes v into buf (capacity ≥ kBoundedNumberChars): fixed-point with `precision` decimals below 1e12,
// "%.*e" above; non-finite values as nan, inf, -inf. Returns the length written.
inline int format_bounded_number(char* buf, std::size_t capacity, double v, int precision) noexcept {
  if (precision < 0) precision = 0;
  if (precision > 9) precision = 9;
  const int n = std::isfinite(v) && std::abs(v) < 1e12 ? std::snprintf(buf, capacity, "%.*f", precision, v)
                                                       : std::snprintf(buf, capacity, "%.*e", precision, v);
  return n < 0 ? 0 : n;
}

}  // namespace aero2::daemon
