// base::AtomicCounters: the one counter-snapshot type of the RT-side classes (base/include/aero2/base/
// atomic_counters.hpp).
#include <catch2/catch.hpp>
#include <cstdint>
#include <thread>

#include "aero2/base/atomic_counters.hpp"

namespace {

struct Stats {
  std::uint64_t sent = 0;
  std::int64_t max_age_ns = 0;
  std::uint32_t ticks = 0;
  int plan = -1;
  bool finished = false;
  std::uint64_t not_counted = 7;  // not named: keeps its default in every snapshot
};
using Counters = aero2::base::AtomicCounters<Stats, &Stats::sent, &Stats::max_age_ns, &Stats::ticks,
                                             &Stats::plan, &Stats::finished>;

}  // namespace

TEST_CASE("AtomicCounters snapshots each named field into the plain struct", "[base][counters]") {
  Counters c;
  Stats s = c.snapshot();
  CHECK(s.sent == 0);
  CHECK(s.plan == -1);  // the plain struct's defaults, not zero
  CHECK_FALSE(s.finished);

  c.add(&Stats::sent);
  c.add(&Stats::sent, 4);
  c.subtract(&Stats::sent);
  c.raise_max(&Stats::max_age_ns, 50);
  c.raise_max(&Stats::max_age_ns, 20);  // lower: stays 50
  c.store(&Stats::ticks, 3);
  c.add_single_writer(&Stats::ticks, 2);
  c.store(&Stats::plan, 2, std::memory_order_release);
  c.store(&Stats::finished, true);
  s = c.snapshot(std::memory_order_acquire);
  CHECK(s.sent == 4);
  CHECK(s.max_age_ns == 50);
  CHECK(s.ticks == 5);
  CHECK(s.plan == 2);
  CHECK(s.finished);
  CHECK(s.not_counted == 7);
  CHECK(c.load(&Stats::sent) == 4);

  c.reset();
  s = c.snapshot();
  CHECK(s.sent == 0);
  CHECK(s.max_age_ns == 0);
  CHECK(s.plan == -1);
  CHECK_FALSE(s.finished);
}

TEST_CASE("AtomicCounters::add loses no count with two writers", "[base][counters]") {
  Counters c;
  constexpr int kEach = 100000;
  auto work = [&] {
    for (int i = 0; i < kEach; ++i) c.add(&Stats::sent);
  };
  std::thread a(work), b(work);
  a.join();
  b.join();
  CHECK(c.snapshot().sent == 2 * kEach);
}
