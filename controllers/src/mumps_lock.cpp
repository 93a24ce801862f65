#include "aero2/controllers/mumps_lock.hpp"

namespace aero2::ctl {

// In the core, below both leaves that solve on MUMPS (mpc/, preview/), so that there is one mutex per
// process whichever of them a program links.
std::mutex& mumps_mutex() {
  static std::mutex m;
  return m;
}

}  // namespace aero2::ctl
