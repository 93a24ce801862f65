// The CAN backend and the plant node, in one process over a socketpair(AF_UNIX, SOCK_SEQPACKET):
// the paper's protocol against the in-process sim backend, and every lost-plant path tick by tick.
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>

#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/metrics.hpp"
#include "test_can_harness.hpp"

using namespace aero2;
using namespace aero2::hal;

namespace {

constexpr double kDeg = 180.0 / 3.14159265358979323846;
constexpr double kT = 0.002;

// The plant end driven by the test itself, for exact tick counts.
struct ManualPlant {
  CanFrameMap map;
  std::unique_ptr<CanLink> link;
  std::uint8_t counter = 0;
  std::uint8_t hb = 0;

  void measurement(std::int32_t counts, std::uint8_t echo = 0xFF) {
    REQUIRE(link->send(encode_measurement(map, MeasurementFrame{counts, std::nullopt, echo, counter++})) ==
            LinkStatus::ok);
  }
  void heartbeat(NodeState s) {
    REQUIRE(link->send(encode_heartbeat(map, true, {s, hb++})) == LinkStatus::ok);
  }
  // Every command frame waiting, in order.
  std::vector<CommandFrame> commands() {
    std::vector<CommandFrame> out;
    ReceivedFrame rf;
    while (link->receive(rf) == LinkStatus::ok) {
      CommandFrame c;
      if (decode_command(map, rf.frame, c)) out.push_back(c);
    }
    return out;
  }
};

struct Rig {
  CanParams params;
  ManualPlant plant;
  std::unique_ptr<CanBackend> backend;

  explicit Rig(CanTiming timing) {
    params.timing = timing;
    params.lost_plant_ticks = 5;
    params.link.connect_timeout_ms = 5000;
    const auto fds = make_seqpacket_pair();
    plant.map = params.map;
    plant.link = SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(params.map));
    backend = std::make_unique<CanBackend>(
        params, kT,
        SeqpacketLink::adopt(fds[0], {wire_id(params.map, params.map.ids.measurement),
                                      wire_id(params.map, params.map.ids.plant_heartbeat)}));
  }

  // configure() with the plant end answering the boot-up heartbeat from a thread, as a node would.
  void configure_and_activate() {
    std::thread answer([this]() {
      ReceivedFrame rf;
      for (int i = 0; i < 500; ++i) {
        if (plant.link->wait_readable(10) != LinkStatus::ok) continue;
        while (plant.link->receive(rf) == LinkStatus::ok) {
          HeartbeatFrame h;
          if (decode_heartbeat(plant.map, rf.frame, h) && h.state == NodeState::boot_up) {
            plant.heartbeat(NodeState::operational);
            plant.measurement(0);
            return;
          }
        }
      }
    });
    backend->configure();
    answer.join();
    backend->activate();
  }
};

}  // namespace

TEST_CASE(
    "80-s LQI protocol through the CAN backend and plant node (lockstep, socketpair) matches the sim backend",
    "[can][backend][acceptance]") {
  const auto config = test::can_test_config();
  const auto profile = rt::ReferenceProfile::paper_80s();

  auto sim = config::make_sim_backend(config);
  const auto ref = test::run_segment(config, *sim, profile);

  const auto fds = make_seqpacket_pair();
  test::PlantThread plant(config.can, config.sim.plant,
                          SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(config.can.map)));
  CanBackend backend(config.can, config.loop.base_period_s,
                     SeqpacketLink::adopt(fds[0],
                                          {wire_id(config.can.map, config.can.map.ids.measurement),
                                           wire_id(config.can.map, config.can.map.ids.plant_heartbeat)},
                                          "socketpair"));
  const auto start = std::chrono::steady_clock::now();
  const auto run = test::run_segment(config, backend, profile);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const auto stats = backend.stats();
  plant.stop();

  REQUIRE_FALSE(ref.faulted);
  INFO("CAN run fault: " << run.fault.message());
  REQUIRE_FALSE(run.faulted);
  REQUIRE(run.samples.size() == ref.samples.size());
  std::vector<double> y_ref, y_can, r;
  double max_diff = 0.0;
  for (std::size_t i = 0; i < ref.samples.size(); ++i) {
    y_ref.push_back(ref.samples[i].pitch_rad * kDeg);
    y_can.push_back(run.samples[i].pitch_rad * kDeg);
    r.push_back(ref.samples[i].reference_rad * kDeg);
    max_diff = std::max(max_diff, std::abs(y_can.back() - y_ref.back()));
  }
  const double mae_ref = eval::mean_abs_error(y_ref, r);
  const double mae_can = eval::mean_abs_error(y_can, r);
  std::printf(
      "80-s profile, LQI: sim backend mean|Δ| %.4f°, CAN lockstep %.4f°, |difference| %.5f°, max sample "
      "difference %.4f°; %zu ticks in %.2f s wall (%.1f µs/tick), longest wait for an answer %.0f µs\n",
      mae_ref, mae_can, std::abs(mae_can - mae_ref), max_diff, run.samples.size(), wall,
      wall * 1e6 / static_cast<double>(run.samples.size()), static_cast<double>(stats.max_wait_ns) * 1e-3);
  std::vector<double> read_can, read_sim;
  for (std::size_t i = 0; i < ref.samples.size(); ++i) {
    read_sim.push_back(ref.samples[i].read_us);
    read_can.push_back(run.samples[i].read_us);
  }
  const auto pc = eval::percentiles(read_can);
  const auto ps = eval::percentiles(read_sim);
  std::printf(
      "backend.read() per tick: CAN lockstep p50 %.1f µs p99 %.1f µs max %.0f µs | sim p50 %.1f µs p99 %.1f "
      "µs\n",
      pc.p50, pc.p99, pc.max, ps.p50, ps.p99);
  CHECK(std::abs(mae_can - mae_ref) <= 0.2);  // the acceptance line
  // The only difference is the 1 mV command quantisation of the frame map; the trajectories stay within a
  // couple of encoder counts (1 count = 0.176°).
  CHECK(max_diff <= 2.0 * 360.0 / config.sim.plant.encoder_counts_per_rev + 1e-9);
  // Tick 0 uses the handshake's measurement; every later tick the answer to the previous tick's command.
  CHECK(stats.measurements == run.samples.size() - 1);
  CHECK(stats.commands == run.samples.size());
}

TEST_CASE("Step +40° through the CAN backend (lockstep) gives the sim backend's step metrics",
          "[can][backend]") {
  const auto config = test::can_test_config();
  const auto profile = rt::ReferenceProfile::step(40.0 / kDeg);
  auto sim = config::make_sim_backend(config);
  const auto ref = test::run_segment(config, *sim, profile);
  const auto fds = make_seqpacket_pair();
  test::PlantThread plant(config.can, config.sim.plant,
                          SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(config.can.map)));
  CanBackend backend(
      config.can, config.loop.base_period_s,
      SeqpacketLink::adopt(fds[0], {wire_id(config.can.map, config.can.map.ids.measurement),
                                    wire_id(config.can.map, config.can.map.ids.plant_heartbeat)}));
  const auto run = test::run_segment(config, backend, profile);
  REQUIRE_FALSE(run.faulted);
  auto metrics = [](const rt::VirtualRunResult& res) {
    std::vector<double> t, y, u;
    for (const auto& s : res.samples) {
      t.push_back(s.time_s);
      y.push_back(s.pitch_rad * kDeg);
      u.push_back(s.voltage);
    }
    return eval::step_metrics(t, y, u, 40.0, 10.0);
  };
  const auto a = metrics(ref);
  const auto b = metrics(run);
  std::printf("step +40: sim e=%.4f Mp=%.3f%% tr=%.4f s | CAN e=%.4f Mp=%.3f%% tr=%.4f s\n",
              a.steady_state_error, a.overshoot_pct, a.rise_time_s, b.steady_state_error, b.overshoot_pct,
              b.rise_time_s);
  CHECK(b.steady_state_error == Approx(a.steady_state_error).margin(0.2));
  CHECK(b.overshoot_pct == Approx(a.overshoot_pct).margin(0.5));
  CHECK(b.rise_time_s == Approx(a.rise_time_s).margin(0.01));
}

TEST_CASE("CAN backend: commands carry the voltage, the enable bit and a rolling counter", "[can][backend]") {
  Rig rig(CanTiming::realtime);
  rig.configure_and_activate();
  // configure() held the drive at 0 V with the amplifiers off.
  auto cmds = rig.plant.commands();
  REQUIRE(cmds.size() == 1);
  CHECK(cmds[0].voltage == 0.0);
  CHECK_FALSE(cmds[0].amplifiers_enabled);
  Measurement m;
  rig.plant.heartbeat(NodeState::operational);
  rig.plant.measurement(100);
  REQUIRE(rig.backend->read(0.0, m) == IoStatus::ok);
  CHECK(m.pitch_counts == 100);
  CHECK(m.pitch_rad == Approx(2.0 * 3.14159265358979 * 100.0 / 2048.0));
  CHECK(std::isnan(m.pitch_rate_rad_s));
  REQUIRE(rig.backend->write(Command{5.0}) == IoStatus::ok);
  REQUIRE(rig.backend->write(Command{-7.25}) == IoStatus::ok);
  cmds = rig.plant.commands();
  REQUIRE(cmds.size() == 2);
  CHECK(cmds[0].voltage == Approx(5.0));
  CHECK(cmds[0].amplifiers_enabled);
  CHECK(cmds[1].voltage == Approx(-7.25));
  CHECK(cmds[1].counter == static_cast<std::uint8_t>(cmds[0].counter + 1));
  rig.backend->deactivate();
  cmds = rig.plant.commands();
  REQUIRE(cmds.size() == 1);
  CHECK(cmds[0].voltage == 0.0);
  CHECK_FALSE(cmds[0].amplifiers_enabled);
  CHECK(rig.backend->write(Command{std::nan("")}) == IoStatus::fault);
  CHECK(rig.backend->fault().code == FaultCode::invalid_command);
}

TEST_CASE("CAN backend (realtime): no measurement for lost_plant_ticks ticks trips, naming the ticks",
          "[can][backend]") {
  Rig rig(CanTiming::realtime);
  rig.configure_and_activate();
  Measurement m;
  std::uint64_t k = 0;
  for (; k < 10; ++k) {
    rig.plant.measurement(static_cast<std::int32_t>(k));
    if (k == 0) rig.plant.heartbeat(NodeState::operational);
    REQUIRE(rig.backend->read(static_cast<double>(k) * kT, m) == IoStatus::ok);
    CHECK(m.pitch_counts == static_cast<std::int32_t>(k));
    REQUIRE(rig.backend->write(Command{1.0}) == IoStatus::ok);
  }
  // The plant goes silent: the last measurement is held for 4 ticks, the 5th trips.
  for (int silent = 1; silent < 5; ++silent, ++k) {
    REQUIRE(rig.backend->read(static_cast<double>(k) * kT, m) == IoStatus::ok);
    CHECK(m.pitch_counts == 9);
  }
  REQUIRE(rig.backend->read(static_cast<double>(k) * kT, m) == IoStatus::fault);
  CHECK(rig.backend->fault().code == FaultCode::device_lost);
  CHECK_THAT(rig.backend->fault().message(), Catch::Contains("lost plant") &&
                                                 Catch::Contains("no measurement") &&
                                                 Catch::Contains("(5 ticks"));
  // Latched: the fault stays even if the plant comes back; deactivate still sends 0 V, amplifiers off.
  rig.plant.measurement(10);
  CHECK(rig.backend->read(static_cast<double>(k + 1) * kT, m) == IoStatus::fault);
  (void)rig.plant.commands();
  rig.backend->deactivate();
  const auto cmds = rig.plant.commands();
  REQUIRE(cmds.size() == 1);
  CHECK(cmds[0].voltage == 0.0);
  CHECK_FALSE(cmds[0].amplifiers_enabled);
}

TEST_CASE("CAN backend: a jump in the measurement counter trips", "[can][backend]") {
  Rig rig(CanTiming::realtime);
  rig.configure_and_activate();
  Measurement m;
  rig.plant.heartbeat(NodeState::operational);
  for (int k = 0; k < 3; ++k) {
    rig.plant.measurement(k);
    REQUIRE(rig.backend->read(k * kT, m) == IoStatus::ok);
  }
  rig.plant.counter++;  // one frame lost on the bus
  rig.plant.measurement(3);
  REQUIRE(rig.backend->read(3 * kT, m) == IoStatus::fault);
  CHECK(rig.backend->fault().code == FaultCode::device_lost);
  CHECK_THAT(rig.backend->fault().message(), Catch::Contains("counter jumped from 3 to 5 (1 frames lost)"));
}

TEST_CASE("CAN backend: several queued measurements in one tick are fine, the newest is used",
          "[can][backend]") {
  Rig rig(CanTiming::realtime);
  rig.configure_and_activate();
  Measurement m;
  rig.plant.heartbeat(NodeState::operational);
  rig.plant.measurement(1);
  REQUIRE(rig.backend->read(0.0, m) == IoStatus::ok);
  for (int i = 2; i <= 4; ++i) rig.plant.measurement(i);
  REQUIRE(rig.backend->read(kT, m) == IoStatus::ok);
  CHECK(m.pitch_counts == 4);
}

TEST_CASE("CAN backend: plant heartbeat stopped, restarted, missing, or the link closed all trip",
          "[can][backend]") {
  Measurement m;
  SECTION("stopped") {
    Rig rig(CanTiming::realtime);
    rig.configure_and_activate();
    rig.plant.measurement(1);
    rig.plant.heartbeat(NodeState::stopped);
    REQUIRE(rig.backend->read(0.0, m) == IoStatus::fault);
    CHECK(rig.backend->fault().code == FaultCode::device_lost);
    CHECK_THAT(rig.backend->fault().message(), Catch::Contains("reports state stopped"));
  }
  SECTION("restarted") {
    Rig rig(CanTiming::realtime);
    rig.configure_and_activate();
    rig.plant.measurement(1);
    rig.plant.heartbeat(NodeState::boot_up);
    REQUIRE(rig.backend->read(0.0, m) == IoStatus::fault);
    CHECK_THAT(rig.backend->fault().message(), Catch::Contains("restarted"));
  }
  SECTION("heartbeat missing") {
    Rig rig(CanTiming::realtime);
    rig.configure_and_activate();
    int k = 0;
    for (; k < 1000; ++k) {
      rig.plant.measurement(k);
      if (rig.backend->read(k * kT, m) != IoStatus::ok) break;
    }
    // heartbeat_timeout 350 ms: the trip comes at the first tick past it (175 or 176 with rounding).
    CHECK(k >= 175);
    CHECK(k <= 176);
    CHECK_THAT(rig.backend->fault().message(), Catch::Contains("no plant heartbeat"));
  }
  SECTION("closed") {
    Rig rig(CanTiming::realtime);
    rig.configure_and_activate();
    rig.plant.measurement(1);
    rig.plant.heartbeat(NodeState::operational);
    REQUIRE(rig.backend->read(0.0, m) == IoStatus::ok);
    rig.plant.link.reset();
    REQUIRE(rig.backend->read(kT, m) == IoStatus::fault);
    CHECK(rig.backend->fault().code == FaultCode::device_lost);
    CHECK_THAT(rig.backend->fault().message(), Catch::Contains("lost plant") &&
                                                   Catch::Contains("closed the link") &&
                                                   Catch::Contains("(1 ticks"));
  }
  SECTION("wrong DLC") {
    Rig rig(CanTiming::realtime);
    rig.configure_and_activate();
    can_frame f = encode_measurement(rig.params.map, {});
    f.len = 4;
    REQUIRE(rig.plant.link->send(f) == LinkStatus::ok);
    REQUIRE(rig.backend->read(0.0, m) == IoStatus::fault);
    CHECK(rig.backend->fault().code == FaultCode::device_error);
    CHECK_THAT(rig.backend->fault().message(),
               Catch::Contains("DLC 4") && Catch::Contains("frame map mismatch"));
  }
}

TEST_CASE("CAN backend (lockstep): no answer to a command within the timeout trips", "[can][backend]") {
  Rig rig(CanTiming::lockstep);
  rig.params.lockstep_timeout_ms = 50;
  rig.backend = nullptr;
  const auto fds = make_seqpacket_pair();
  rig.plant.link = SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(rig.params.map));
  rig.backend = std::make_unique<CanBackend>(
      rig.params, kT,
      SeqpacketLink::adopt(fds[0], {wire_id(rig.params.map, rig.params.map.ids.measurement),
                                    wire_id(rig.params.map, rig.params.map.ids.plant_heartbeat)}));
  rig.configure_and_activate();
  Measurement m;
  REQUIRE(rig.backend->read(0.0, m) == IoStatus::ok);  // the boot-up answer, no command outstanding yet
  REQUIRE(rig.backend->write(Command{2.0}) == IoStatus::ok);
  const auto cmds = rig.plant.commands();
  REQUIRE(cmds.size() == 1);
  CHECK(cmds[0].counter == 0);
  // The answer echoes the command's counter; one that echoes another command does not count.
  rig.plant.measurement(7, /*echo=*/0xFF);
  const auto t0 = std::chrono::steady_clock::now();
  REQUIRE(rig.backend->read(kT, m) == IoStatus::fault);
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  CHECK(waited >= 0.045);
  CHECK(waited < 2.0);
  CHECK_THAT(rig.backend->fault().message(), Catch::Contains("no answer to command #0 within 50 ms"));
}

TEST_CASE("CAN backend: configure() without a plant fails in bounded time, naming the link",
          "[can][backend]") {
  CanParams p;
  p.link.connect_timeout_ms = 100;
  const auto fds = make_seqpacket_pair();
  CanBackend backend(p, kT, SeqpacketLink::adopt(fds[0], {}, "seqpacket test-link"));
  const auto t0 = std::chrono::steady_clock::now();
  CHECK_THROWS_WITH(backend.configure(),
                    Catch::Contains("no plant answered on seqpacket test-link within 100 ms"));
  CHECK(std::chrono::steady_clock::now() - t0 < std::chrono::seconds(3));
  ::close(fds[1]);
}

TEST_CASE(
    "CAN plant node (lockstep): a controller boot-up resets the plant, each command advances one period",
    "[can][plant_node]") {
  auto config = test::can_test_config();
  config.sim.plant.imbalance = 0.5;  // so that the plant moves at 0 V and a reset is visible
  const auto fds = make_seqpacket_pair();
  test::PlantThread plant(config.can, config.sim.plant,
                          SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(config.can.map)));
  auto link = SeqpacketLink::adopt(fds[0], {wire_id(config.can.map, config.can.map.ids.measurement)});
  const auto& map = config.can.map;
  auto next_measurement = [&]() {
    ReceivedFrame rf;
    MeasurementFrame m;
    for (int i = 0; i < 500; ++i) {
      if (link->wait_readable(10) != LinkStatus::ok) continue;
      if (link->receive(rf) == LinkStatus::ok && decode_measurement(map, rf.frame, m)) return m;
    }
    FAIL("no measurement from the plant node");
    return m;
  };
  REQUIRE(link->send(encode_heartbeat(map, false, {NodeState::boot_up, 0})) == LinkStatus::ok);
  CHECK(next_measurement().command_echo == 0xFF);
  sim::SimPlant reference(config.sim.plant);
  reference.reset({}, 0.0);
  MeasurementFrame m;
  for (std::uint8_t c = 0; c < 200; ++c) {
    REQUIRE(link->send(encode_command(map, {0.0, true, c})) == LinkStatus::ok);
    m = next_measurement();
    CHECK(m.command_echo == c);
    reference.advance(0.0, config.loop.base_period_s);
  }
  CHECK(m.pitch_counts == reference.encoder_counts());
  CHECK(m.pitch_counts > 10);  // the imbalance moved it
  REQUIRE(link->send(encode_heartbeat(map, false, {NodeState::boot_up, 1})) == LinkStatus::ok);
  m = next_measurement();
  CHECK(m.pitch_counts == 0);
  plant.stop();
  CHECK(plant.node().stats().resets == 2);
  CHECK(plant.node().stats().commands == 200);
}

TEST_CASE("CAN plant node (realtime): without commands the drive times out to 0 V", "[can][plant_node]") {
  auto config = test::can_test_config();
  config.can.timing = CanTiming::realtime;
  config.can.plant.command_timeout_s = 0.02;
  const auto fds = make_seqpacket_pair();
  test::PlantThread plant(config.can, config.sim.plant,
                          SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(config.can.map)));
  auto link = SeqpacketLink::adopt(fds[0], {wire_id(config.can.map, config.can.map.ids.measurement)});
  // 24 V for 100 ms of commands, then silence. Held, 24 V would drive the beam into its stop (62°, 1.08 rad)
  // within 1.5 s (24 V exceeds what gravity can hold at any angle); with the drive timed out to 0 V it swings
  // as a pendulum from ω ≈ 0.16 rad/s, an amplitude near 0.2 rad. 0.8 rad leaves room for a plant thread
  // stalled a few hundred ms with the last voltage (a shared, loaded machine).
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(100);
  for (std::uint8_t i = 0; std::chrono::steady_clock::now() < until; ++i) {
    REQUIRE(link->send(encode_command(config.can.map, {24.0, true, i})) == LinkStatus::ok);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    ReceivedFrame rf;
    while (link->receive(rf) == LinkStatus::ok) {
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  plant.stop();
  const auto& s = plant.node().plant().state();
  CHECK(plant.node().stats().command_timeouts >= 1);
  CHECK(s.pitch_rad < 0.8);
  CHECK(plant.node().stats().measurements > 100);
}

TEST_CASE("CAN backend + plant node in real time: the loop tracks, a hung plant trips the loop in N ticks",
          "[can][backend][realtime]") {
  auto config = test::can_test_config();
  config.can.timing = CanTiming::realtime;
  // A machine shared by several builds can stall a thread for 100 ms; the trip count is exact in ticks
  // whatever the bound, so a generous one keeps the tracking phase free of stall trips.
  config.can.lost_plant_ticks = 250;
  config.can.heartbeat_timeout_s = 2.0;
  const auto fds = make_seqpacket_pair();
  test::PlantThread plant(config.can, config.sim.plant,
                          SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(config.can.map)));
  CanBackend backend(
      config.can, config.loop.base_period_s,
      SeqpacketLink::adopt(fds[0], {wire_id(config.can.map, config.can.map.ids.measurement),
                                    wire_id(config.can.map, config.can.map.ids.plant_heartbeat)}));
  auto ctrl = config::make_controller(config, "lqi");
  ctrl->prepare(ctl::ExecutionMode::real_time);
  ctl::Controller* slots[] = {ctrl.get()};
  rt::ControlLoop loop(config.loop, backend, slots, 0);
  backend.configure();
  backend.activate();
  loop.request_arm(true);
  const double target = 10.0 / kDeg;
  const auto start = std::chrono::steady_clock::now();
  std::uint64_t k = 0;
  auto tick_until = [&](double t_end) {
    for (; static_cast<double>(k) * kT < t_end; ++k) {
      std::this_thread::sleep_until(start + std::chrono::microseconds(2000 * k));
      if (loop.tick(k, target) == rt::LoopState::faulted) return false;
    }
    return true;
  };
  const bool ran = tick_until(4.0);
  INFO("fault before the mute at tick " << k << ": " << loop.fault().message());
  REQUIRE(ran);
  const double pitch = loop.last().pitch_rad * kDeg;
  std::printf(
      "realtime CAN loop: pitch %.2f° after 4 s at a 10° reference; measurement age last %.0f µs, max %.0f "
      "µs\n",
      pitch, static_cast<double>(backend.stats().last_age_ns) * 1e-3,
      static_cast<double>(backend.stats().max_age_ns) * 1e-3);
  CHECK(pitch == Approx(10.0).margin(1.5));
  plant.node().set_mute(true);
  const std::uint64_t muted_at = k;
  tick_until(static_cast<double>(k) * kT + 2.0);
  REQUIRE(loop.state() == rt::LoopState::faulted);
  const std::uint64_t ticks = k - muted_at;
  std::printf("realtime CAN loop: plant muted at tick %llu, safe state at tick %llu (%llu ticks): %s\n",
              static_cast<unsigned long long>(muted_at), static_cast<unsigned long long>(k),
              static_cast<unsigned long long>(ticks), loop.fault().message());
  CHECK(loop.fault().code == FaultCode::device_lost);
  CHECK_THAT(loop.fault().message(), Catch::Contains("(250 ticks"));
  // No later than N ticks after the plant went silent (+1: a frame may have been in flight); earlier when the
  // last frame came a tick or two before the mute (the two clocks are not in phase).
  CHECK(ticks <= 251);
  CHECK(loop.last().voltage == 0.0);
}
