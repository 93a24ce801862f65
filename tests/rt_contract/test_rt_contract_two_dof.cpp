// The real-time contract for the 2-DOF pieces (docs/two-dof.md): what the RT thread will run once the loop
// carries two axes — the MIMO LQI's reset() and update() and, for the sim backend, the 2-DOF plant's encoder
// read and advance() — watched for 10,000 ticks on a thread of its own: no heap allocation or release, no
// lock, no system call (the hooks of rt_watch.hpp and syscall_watch.hpp, as every controller's case in
// test_rt_contract.cpp).
#include <catch2/catch.hpp>
#include <cstdlib>
#include <exception>
#include <numbers>
#include <string>
#include <thread>

#include "aero2/controllers/two_dof_lqi.hpp"
#include "aero2/sim/two_dof_plant.hpp"
#include "rt_watch.hpp"
#include "syscall_watch.hpp"

namespace aero2::rt_contract {

TEST_CASE("RT contract: the 2-DOF LQI and the 2-DOF plant, 10,000 ticks", "[rt_contract][two_dof]") {
  sim::TwoDofPlant plant(sim::TwoDofPlantParams{});  // constructed off the watched thread, as configure does
  ctl::TwoDofLqi lqi(ctl::TwoDofLqiParams{});
  plant.reset({});
  syswatch::Supervisor supervisor;
  std::string unwatched;
  rtwatch::Report heap;
  syswatch::Counts syscalls;
  double last_yaw = 0.0;
  std::exception_ptr error;
  std::thread rt([&] {
    try {
      supervisor.install();
    } catch (const std::exception& e) {
      unwatched = e.what();
    }
    void* volatile warm =
        std::malloc(1);  // the thread's malloc arena, once per thread (test_rt_contract.cpp)
    std::free(warm);
    try {
      supervisor.start();
      rtwatch::start();
      ctl::TwoDofMeasurement m;
      for (int k = 0; k < 10000; ++k) {
        const sim::TwoDofCounts c = plant.encoder_counts();
        m.pitch_rad = plant.pitch_counts_to_rad(c.pitch);
        m.yaw_rad = plant.yaw_counts_to_rad(c.yaw);
        if (k == 0) lqi.reset(m);
        // A pitch step and a yaw step within the 20 s: both axes and the saturation branch run.
        const ctl::TwoDofReference r{k >= 1000 ? 10.0 * std::numbers::pi / 180 : 0.0,
                                     k >= 5000 ? -std::numbers::pi / 2 : 0.0};
        const ctl::TwoDofVoltages u = lqi.update(m, r);
        plant.advance(u.pitch_rotor, u.yaw_rotor, 0.002);
        m.applied_pitch_rotor_v = u.pitch_rotor;
        m.applied_yaw_rotor_v = u.yaw_rotor;
      }
      heap = rtwatch::stop();
      syscalls = supervisor.stop();
      last_yaw = plant.state().yaw_rad;
    } catch (...) {
      error = std::current_exception();
    }
  });
  rt.join();
  if (error) std::rethrow_exception(error);
  INFO(heap.describe());
  CHECK(heap.total() == 0);
  if (unwatched.empty()) {
    INFO(syscalls.describe());
    CHECK(syscalls.total() == 0);
  } else {
    WARN("system calls not counted: " << unwatched);
  }
  CHECK(last_yaw < -0.5);  // the loop really ran: the yaw went most of the way to −90°
}

}  // namespace aero2::rt_contract
