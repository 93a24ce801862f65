// Numbers as a person reads them: a value that rounds to zero at the decimals shown is shown as 0, not as
// "-0.00" (a beam resting at −0.001° is level to the reader; a minus sign there reads as a direction).
// Used by every text a person reads: the results table, aero2ctl's replies, status lines, the metrics.
// Header-only, allocation-free, real-time safe (but no RT code formats text).
#pragma once

#include <cmath>

namespace aero2 {

// v, or +0.0 when v shows as zero with `decimals` digits after the point (NaN and infinities unchanged).
inline double display_number(double v, int decimals) noexcept {
  if (!std::isfinite(v)) return v;
  const double half_unit = 0.5 * std::pow(10.0, -decimals);
  return std::abs(v) < half_unit ? 0.0 : v;
}

// v with a negative zero turned positive (for formats that show every significant digit, such as %g).
inline double display_number(double v) noexcept {
  return v + 0.0;
}

}  // namespace aero2
