// The CAN links: the seqpacket link carries can_frame records with the same filter and timestamps as
// SocketCAN; SocketCAN failures give one-line messages with the fix.
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <thread>

#include "aero2/can/can_frame_map.hpp"
#include "aero2/can/can_link.hpp"
#include "test_can_harness.hpp"

using namespace aero2::hal;

namespace {

std::int64_t realtime_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

std::filesystem::path temp_socket_path(const char* name) {
  char dir[] = "/tmp/aero2-can-XXXXXX";
  REQUIRE(::mkdtemp(dir) != nullptr);
  return std::filesystem::path(dir) / name;
}

}  // namespace

TEST_CASE("A seqpacket link carries can_frame records, filtered and timestamped", "[can][link]") {
  CanFrameMap map;
  const auto fds = make_seqpacket_pair();
  auto controller = SeqpacketLink::adopt(fds[0], {wire_id(map, map.ids.measurement)});
  auto plant = SeqpacketLink::adopt(fds[1], {wire_id(map, map.ids.command)});

  ReceivedFrame rf;
  CHECK(controller->receive(rf) == LinkStatus::empty);
  CHECK(controller->wait_readable(0) == LinkStatus::empty);

  const std::int64_t before = realtime_ns();
  // A heartbeat is not in the controller's filter here and must be skipped; the measurement passes.
  REQUIRE(plant->send(encode_heartbeat(map, true, {NodeState::operational, 1})) == LinkStatus::ok);
  MeasurementFrame m;
  m.pitch_counts = 1234;
  m.counter = 5;
  REQUIRE(plant->send(encode_measurement(map, m)) == LinkStatus::ok);
  const std::int64_t after = realtime_ns();

  REQUIRE(controller->wait_readable(1000) == LinkStatus::ok);
  REQUIRE(controller->receive(rf) == LinkStatus::ok);
  MeasurementFrame back;
  REQUIRE(decode_measurement(map, rf.frame, back));
  CHECK(back.pitch_counts == 1234);
  CHECK(back.counter == 5);
  // The socket's receive timestamp lies between the send calls' clock reads.
  CHECK(rf.rx_time_ns >= before);
  CHECK(rf.rx_time_ns <= after);
  CHECK(controller->receive(rf) == LinkStatus::empty);

  REQUIRE(controller->send(encode_command(map, {3.0, true, 1})) == LinkStatus::ok);
  REQUIRE(plant->receive(rf) == LinkStatus::ok);
  CHECK(classify(map, rf.frame) == FrameKind::command);

  plant.reset();  // the peer closes
  CHECK(controller->wait_readable(1000) != LinkStatus::empty);
  CHECK(controller->receive(rf) == LinkStatus::closed);
  CHECK(controller->send(encode_command(map, {})) == LinkStatus::closed);
}

TEST_CASE("A seqpacket record that is not a can_frame is reported malformed", "[can][link]") {
  const auto fds = make_seqpacket_pair();
  auto link = SeqpacketLink::adopt(fds[0], {0x182});
  const char junk[5] = {1, 2, 3, 4, 5};
  REQUIRE(::send(fds[1], junk, sizeof junk, 0) == 5);
  ReceivedFrame rf;
  CHECK(link->receive(rf) == LinkStatus::malformed);
  CHECK(link->malformed_count() == 1);
  ::close(fds[1]);
}

TEST_CASE("adopt() refuses a descriptor that is not a seqpacket socket", "[can][link]") {
  int sv[2];
  REQUIRE(::socketpair(AF_UNIX, SOCK_STREAM, 0, sv) == 0);
  CHECK_THROWS_WITH(SeqpacketLink::adopt(sv[0], {}), Catch::Contains("not an AF_UNIX SOCK_SEQPACKET"));
  ::close(sv[0]);
  ::close(sv[1]);
}

TEST_CASE("A named seqpacket socket: connect waits for the listener, a stale file is replaced",
          "[can][link]") {
  const auto path = temp_socket_path("plant.sock");
  CanFrameMap map;
  // Nobody listens: connect retries for the timeout, then names the path and the fix.
  CHECK_THROWS_WITH(SeqpacketLink::connect(path.string(), {}, 100),
                    Catch::Contains("no plant listening at seqpacket:" + path.string()) &&
                        Catch::Contains("aero2-plant --seqpacket"));
  { SeqpacketListener first(path.string()); }
  {
    // A socket file left behind (a killed plant does not unlink it) is replaced by the next listener.
    const int fd = ::socket(AF_UNIX, SOCK_SEQPACKET, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
    REQUIRE(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0);
    ::close(fd);
    REQUIRE(std::filesystem::exists(path));
  }
  SeqpacketListener listener(path.string());
  std::unique_ptr<SeqpacketLink> controller;
  std::thread connector([&]() {
    controller = SeqpacketLink::connect(path.string(), {wire_id(map, map.ids.measurement)}, 5000);
  });
  auto plant = listener.accept({wire_id(map, map.ids.command)}, 5000);
  connector.join();
  REQUIRE(plant != nullptr);
  REQUIRE(controller != nullptr);
  CHECK(std::string(controller->describe()) == "seqpacket:" + path.string());
  REQUIRE(plant->send(encode_measurement(map, {})) == LinkStatus::ok);
  ReceivedFrame rf;
  REQUIRE(controller->wait_readable(1000) == LinkStatus::ok);
  CHECK(controller->receive(rf) == LinkStatus::ok);
  std::filesystem::remove_all(path.parent_path());
}

TEST_CASE("SocketCAN failures are one line naming the interface and the fix", "[can][link]") {
  const std::string no_kernel = socketcan_error_message("vcan0", SocketCanStep::socket, EAFNOSUPPORT);
  CHECK_THAT(no_kernel, Catch::Contains("vcan0") && Catch::Contains("no CAN support") &&
                            Catch::Contains("modprobe can can_raw vcan"));
  const std::string unknown = socketcan_error_message("vcan7", SocketCanStep::interface_index, ENODEV);
  CHECK_THAT(unknown, Catch::Contains("'vcan7'") && Catch::Contains("ip link add dev vcan7 type vcan"));
  const std::string down = socketcan_error_message("can1", SocketCanStep::interface_flags, ENETDOWN);
  CHECK_THAT(down, Catch::Contains("can1 is down") && Catch::Contains("ip link set up can1"));
  for (const auto& m : {no_kernel, unknown, down}) CHECK(m.find('\n') == std::string::npos);

  // On this machine: whichever way opening fails, it is one of those lines.
  std::string why;
  if (!aero2::test::vcan_usable("vcan0", why)) {
    WARN("SocketCAN not usable here: " << why);
  }
  try {
    auto link = SocketCanLink::open("aero2nosuch0", {0x182});
    FAIL("opening a non-existent interface succeeded");
  } catch (const CanLinkError& e) {
    const std::string m = e.what();
    INFO(m);
    CHECK(m.find('\n') == std::string::npos);
    const bool no_can = m.find("no CAN support") != std::string::npos;
    const bool no_if = m.find("no interface named 'aero2nosuch0'") != std::string::npos;
    CHECK((no_can || no_if));
    if (no_can) CHECK_THAT(m, Catch::Contains("modprobe can can_raw vcan"));
  }
}
