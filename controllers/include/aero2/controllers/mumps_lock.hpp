// The one process-wide mutex for every Ipopt call that may reach MUMPS: MUMPS (dmumps_seq) keeps global state
// and Ipopt 3.11 does not serialise it, so two solvers on MUMPS on two threads could corrupt each other (the
// evaluation runs several controllers on parallel threads). Held by the MPC's sparse solves
// (mpc_solver.cpp) and the preview planner (preview_plan.cpp). Not real-time safe.
#pragma once

#include <mutex>

namespace aero2::ctl {

std::mutex& mumps_mutex();

}  // namespace aero2::ctl
