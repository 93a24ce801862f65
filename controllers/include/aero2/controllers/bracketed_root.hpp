// The root of a continuous function bracketed by [lo, hi] (f(lo) < 0 ≤ f(hi)) by Illinois false position:
// superlinear on smooth functions, and it never leaves the bracket, like bisection. Used by the time-optimal
// plans (fast's switching tick) and by the tracking limit (the switch time of the bound).
//
// Real-time safe for a callable f that is: no allocation, at most max_iterations calls of f.
#pragma once

#include <cmath>

namespace aero2::ctl {

// Returns the last estimate: when |f(x)| < f_tol, when the bracket is narrower than x_tol, or after
// max_iterations evaluations.
template <typename F>
double illinois_root(const F& f, double lo, double hi, double f_lo, double f_hi, int max_iterations,
                     double f_tol, double x_tol) noexcept {
  double x = hi;
  int side = 0;
  for (int i = 0; i < max_iterations; ++i) {
    x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
    const double fx = f(x);
    if (std::abs(fx) < f_tol || hi - lo < x_tol) break;
    if (fx < 0.0) {
      lo = x;
      f_lo = fx;
      if (side == -1) f_hi *= 0.5;  // the same end twice: halve the other's weight (the Illinois step)
      side = -1;
    } else {
      hi = x;
      f_hi = fx;
      if (side == 1) f_lo *= 0.5;
      side = 1;
    }
  }
  return x;
}

}  // namespace aero2::ctl
