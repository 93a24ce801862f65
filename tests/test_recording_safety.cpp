// Issue 11, the recorder and the text writers: whole records on disk, a torn tail read back as such, a file
// truncated, replaced or removed under the recorder reported as a failure, a second recorder refused instead
// of truncating the first one's file, a full disk, and extreme values (±1e308, ±inf, NaN) in CSV, binary
// and telemetry.
#include <fcntl.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <thread>

#include "aero2/daemon/sample_recorder.hpp"
#include "aero2/daemon/telemetry_sender.hpp"
#include "test_daemon_harness.hpp"

using namespace aero2;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

rt::TickRecord record(std::uint64_t seq, double value = 0.1) {
  rt::TickRecord r;
  r.seq = seq;
  r.sample.tick = seq;
  r.sample.time_s = static_cast<double>(seq) * 0.002;
  r.sample.pitch_rad = value;
  r.sample.reference_rad = value;
  r.sample.voltage = value;
  r.sample.controller_voltage = value;
  r.sample.pitch_rate_rad_s = value;
  r.sample.truth_pitch_rad = value;
  r.wakeup_latency_us = 12.5F;
  return r;
}

daemon::RecordParams params(const std::filesystem::path& path, daemon::RecordFormat format) {
  daemon::RecordParams p;
  p.path = path;
  p.format = format;
  p.queue_capacity = 4096;
  return p;
}

// Offers records first..last-1 and waits until the writer has handed them to the kernel.
void feed(daemon::SampleRecorder& rec, std::uint64_t first, std::uint64_t last) {
  for (std::uint64_t i = first; i < last; ++i) rec.offer(record(i));
  const auto t0 = std::chrono::steady_clock::now();
  while (rec.status().written < last && rec.status().error.empty() &&
         std::chrono::steady_clock::now() - t0 < std::chrono::seconds(10)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(60));  // ≥ two writer wake-ups: the batch is written
}

std::uintmax_t size_of(const std::filesystem::path& p) {
  return std::filesystem::file_size(p);
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  while (pos < text.size()) {
    const auto nl = text.find('\n', pos);
    if (nl == std::string::npos) {
      out.push_back(text.substr(pos));  // a torn last line (no newline)
      break;
    }
    out.push_back(text.substr(pos, nl - pos));
    pos = nl + 1;
  }
  return out;
}

std::size_t fields(const std::string& line) {
  return static_cast<std::size_t>(std::count(line.begin(), line.end(), ',')) + 1;
}

}  // namespace

TEST_CASE("the recorder hands whole records to the kernel after each batch, the reader reports a torn tail",
          "[daemon][recording]") {
  test::TempDir dir;
  const auto path = dir.path() / "r.bin";
  daemon::SampleRecorder rec(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
  rec.start();
  feed(rec, 0, 500);
  // While the recorder runs (no close, no flush at exit) the file already holds every record offered, whole.
  const auto live = daemon::read_binary_recording(path);
  CHECK(live.records.size() == 500);
  CHECK(live.torn_bytes == 0);
  CHECK(live.sequence_breaks == 0);
  rec.stop();
  CHECK_FALSE(rec.failed());

  // A crash mid-record (what SIGKILL during write(2) or a power loss leaves): cut 50 bytes into the last one.
  const auto full = size_of(path);
  std::filesystem::resize_file(path, full - 96 + 50);
  const auto torn = daemon::read_binary_recording(path);
  REQUIRE(torn.records.size() == 499);
  CHECK(torn.torn_bytes == 50);
  CHECK(torn.records.back().seq == 498);
  CHECK(torn.controllers == std::vector<std::string>{"lqi"});
}

TEST_CASE("the CSV recorder writes whole lines only", "[daemon][recording]") {
  test::TempDir dir;
  const auto path = dir.path() / "r.csv";
  daemon::SampleRecorder rec(params(path, daemon::RecordFormat::csv), {"lqi"}, 0.002);
  rec.start();
  feed(rec, 0, 300);
  const std::string text = test::read_text(path);  // read while recording
  REQUIRE(!text.empty());
  CHECK(text.back() == '\n');
  const auto lines = lines_of(text);
  REQUIRE(lines.size() == 301);
  for (std::size_t i = 1; i < lines.size(); ++i) {
    REQUIRE(fields(lines[i]) == 20);
    CHECK(lines[i].rfind(std::to_string(i - 1) + ",", 0) == 0);
  }
  rec.stop();
}

TEST_CASE("a second recorder refuses a file being recorded, the first one's file stays intact",
          "[daemon][recording]") {
  test::TempDir dir;
  const auto path = dir.path() / "shared.bin";
  daemon::SampleRecorder first(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
  first.start();
  feed(first, 0, 200);
  const auto before = size_of(path);
  try {
    daemon::SampleRecorder second(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
    FAIL("the second recorder opened a file being recorded");
  } catch (const std::runtime_error& e) {
    CHECK_THAT(e.what(),
               Catch::Contains("shared.bin") && Catch::Contains("being recorded by another process"));
  }
  CHECK(size_of(path) == before);  // not truncated, nothing written
  feed(first, 200, 400);
  first.stop();
  CHECK_FALSE(first.failed());
  const auto rec = daemon::read_binary_recording(path);
  CHECK(rec.records.size() == 400);
  CHECK(rec.sequence_breaks == 0);
  CHECK(rec.torn_bytes == 0);
  // Recording again into the same file from the same recorder is allowed (its own lock does not refuse it).
  daemon::SampleRecorder again(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
  again.begin(path, daemon::RecordFormat::binary);
  again.stop();
  CHECK_FALSE(again.failed());
}

TEST_CASE("a recording truncated, replaced or removed under the recorder is reported and fails the run",
          "[daemon][recording]") {
  test::TempDir dir;
  SECTION("truncated (what the second daemon's O_TRUNC did before issue 11)") {
    const auto path = dir.path() / "t.bin";
    daemon::SampleRecorder rec(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
    rec.start();
    feed(rec, 0, 100);
    {
      // Truncate and write a foreign header, exactly as a second writer opening with O_TRUNC would.
      const int fd = ::open(path.c_str(), O_WRONLY | O_TRUNC);
      REQUIRE(fd >= 0);
      REQUIRE(::write(fd, "AERO2REC", 8) == 8);
      ::close(fd);
    }
    feed(rec, 100, 200);
    rec.stop();
    CHECK(rec.failed());
    CHECK_THAT(rec.status().error, Catch::Contains("t.bin") && Catch::Contains("truncated"));
  }
  SECTION("replaced by another file") {
    const auto path = dir.path() / "r.bin";
    daemon::SampleRecorder rec(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
    rec.start();
    feed(rec, 0, 100);
    std::ofstream(dir.path() / "other") << "x";
    std::filesystem::rename(dir.path() / "other", path);
    std::this_thread::sleep_for(std::chrono::milliseconds(1100));  // the path is checked once a second
    feed(rec, 100, 200);
    rec.stop();
    CHECK(rec.failed());
    CHECK_THAT(rec.status().error, Catch::Contains("replaced"));
  }
  SECTION("removed") {
    const auto path = dir.path() / "gone.bin";
    daemon::SampleRecorder rec(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
    rec.start();
    feed(rec, 0, 100);
    std::filesystem::remove(path);
    std::this_thread::sleep_for(std::chrono::milliseconds(1100));
    feed(rec, 100, 200);
    rec.stop();
    CHECK(rec.failed());
    CHECK_THAT(rec.status().error, Catch::Contains("removed"));
    CHECK_FALSE(rec.status().active);
  }
}

TEST_CASE("a full disk is an error with the cause, and what was written before it stays readable",
          "[daemon][recording]") {
  // While recording: a 64-KiB tmpfs fills up (needs root to mount; CI runs as root). (/dev/full, used
  // here before, is a device: refused before any write since issue 30.)
  test::TempDir dir;
  const auto mnt = dir.path() / "small";
  std::filesystem::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=64k") != 0) {
    WARN("cannot mount a tmpfs (" << std::strerror(errno) << "): the mid-recording full disk is not tested");
    return;
  }
  struct Unmount {
    std::filesystem::path p;
    ~Unmount() { ::umount2(p.c_str(), MNT_DETACH); }
  } unmount{mnt};
  const auto path = mnt / "full.bin";
  daemon::SampleRecorder rec(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
  rec.start();
  feed(rec, 0, 2000);  // 192 KB: three times what fits
  rec.stop();
  CHECK(rec.failed());
  CHECK_THAT(rec.status().error, Catch::Contains("full.bin") && Catch::Contains("No space left on device"));
  const auto file = daemon::read_binary_recording(path);
  CHECK(file.records.size() > 500);  // 64 KiB less the header
  CHECK(file.sequence_breaks == 0);
  CHECK(file.torn_bytes < 96);
}

namespace {

// Counts the whole CSV rows after the header and tells whether the file ends on a row boundary.
std::size_t csv_rows(const std::filesystem::path& path, bool& ends_whole) {
  const std::string text = test::read_text(path);
  ends_whole = !text.empty() && text.back() == '\n';
  const auto lines = lines_of(text);
  std::size_t rows = 0;
  if (lines.empty()) return 0;
  const auto columns = fields(lines[0]);  // as many as the header names
  for (std::size_t i = 1; i < lines.size(); ++i)
    if (fields(lines[i]) == columns && (i + 1 < lines.size() || ends_whole)) ++rows;
  return rows;
}

}  // namespace

TEST_CASE("a full disk leaves whole rows only, and `written` is exactly the rows on disk",
          "[daemon][recording]") {
  // Issue 30 case 9: before, the CSV ended in a torn row and `written` counted the rows still buffered
  // (10,547 written, 10,543 on disk). A 64-KiB tmpfs fills up mid-recording (root only; CI runs as root):
  // the real kernel's short write, not a simulation.
  test::TempDir dir;
  const auto mnt = dir.path() / "small";
  std::filesystem::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=64k") != 0) {
    WARN("cannot mount a tmpfs (" << std::strerror(errno) << "): the full disk is not tested");
    return;
  }
  struct Unmount {
    std::filesystem::path p;
    ~Unmount() { ::umount2(p.c_str(), MNT_DETACH); }
  } unmount{mnt};
  SECTION("CSV") {
    const auto path = mnt / "full.csv";
    daemon::SampleRecorder rec(params(path, daemon::RecordFormat::csv), {"lqi"}, 0.002);
    rec.start();
    feed(rec, 0, 4000);  // ≈ 400 KB: six times what fits
    rec.stop();
    CHECK(rec.failed());
    CHECK_THAT(rec.status().error, Catch::Contains("No space left on device"));
    bool whole = false;
    const std::size_t rows = csv_rows(path, whole);
    INFO("rows on disk " << rows << ", written " << rec.status().written << ", file "
                         << std::filesystem::file_size(path) << " bytes");
    CHECK(whole);  // before: false (a torn last row)
    CHECK(rec.status().written == rows);
    CHECK(rows > 300);
  }
  SECTION("binary") {
    const auto path = mnt / "full.bin";
    daemon::SampleRecorder rec(params(path, daemon::RecordFormat::binary), {"lqi"}, 0.002);
    rec.start();
    feed(rec, 0, 2000);
    rec.stop();
    CHECK(rec.failed());
    const auto file = daemon::read_binary_recording(path);
    INFO("records on disk " << file.records.size() << ", written " << rec.status().written);
    CHECK(file.torn_bytes == 0);
    CHECK(rec.status().written == file.records.size());
    CHECK(file.sequence_breaks == 0);
  }
}

TEST_CASE("record.path naming a symbolic link, a hard link or a FIFO is refused before anything is written",
          "[daemon][recording][hostile]") {
  // Issue 30 case 8: before, the link was followed and its target truncated and overwritten.
  test::TempDir dir;
  test::TempDir elsewhere;
  const auto target = elsewhere.path() / "precious.txt";
  { std::ofstream(target) << "not a recording\n"; }
  SECTION("symbolic link") {
    const auto link = dir.path() / "link.csv";
    std::filesystem::create_symlink(target, link);
    CHECK_THROWS_WITH(daemon::SampleRecorder(params(link, daemon::RecordFormat::csv), {"lqi"}, 0.002),
                      Catch::Contains("link.csv") && Catch::Contains("symbolic link"));
  }
  SECTION("dangling symbolic link") {
    const auto link = dir.path() / "dangling.csv";
    std::filesystem::create_symlink(elsewhere.path() / "created.txt", link);
    CHECK_THROWS_WITH(daemon::SampleRecorder(params(link, daemon::RecordFormat::csv), {"lqi"}, 0.002),
                      Catch::Contains("symbolic link"));
    CHECK_FALSE(std::filesystem::exists(elsewhere.path() / "created.txt"));
  }
  SECTION("hard link") {
    const auto link = dir.path() / "hard.csv";
    std::filesystem::create_hard_link(target, link);
    CHECK_THROWS_WITH(daemon::SampleRecorder(params(link, daemon::RecordFormat::csv), {"lqi"}, 0.002),
                      Catch::Contains("hard links"));
  }
  SECTION("FIFO without a reader (the open cannot block)") {
    const auto fifo = dir.path() / "fifo.csv";
    REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
    const auto t0 = std::chrono::steady_clock::now();
    CHECK_THROWS_WITH(daemon::SampleRecorder(params(fifo, daemon::RecordFormat::csv), {"lqi"}, 0.002),
                      Catch::Contains("FIFO"));
    CHECK(std::chrono::steady_clock::now() - t0 < std::chrono::seconds(1));
  }
  SECTION("a device") {
    CHECK_THROWS_WITH(daemon::SampleRecorder(params("/dev/full", daemon::RecordFormat::csv), {"lqi"}, 0.002),
                      Catch::Contains("/dev/full") && Catch::Contains("not a regular file"));
  }
  CHECK(test::read_text(target) == "not a recording\n");
}

TEST_CASE("extreme values (±1e308, ±inf, NaN) are recorded exactly in binary and within bounds in CSV",
          "[daemon][recording]") {
  const double values[] = {1e308, -1e308, kInf, -kInf, kNaN, 5e-324, -0.0, 123.456};
  test::TempDir dir;
  const auto bin = dir.path() / "x.bin";
  const auto csv = dir.path() / "x.csv";
  {
    daemon::SampleRecorder b(params(bin, daemon::RecordFormat::binary), {"lqi"}, 0.002);
    daemon::SampleRecorder c(params(csv, daemon::RecordFormat::csv), {"lqi"}, 0.002);
    b.start();
    c.start();
    for (std::uint64_t i = 0; i < std::size(values); ++i) {
      b.offer(record(i, values[i]));
      c.offer(record(i, values[i]));
    }
    b.stop();
    c.stop();
    CHECK_FALSE(b.failed());
    CHECK_FALSE(c.failed());
  }
  const auto rec = daemon::read_binary_recording(bin);
  REQUIRE(rec.records.size() == std::size(values));
  for (std::size_t i = 0; i < std::size(values); ++i) {
    const double got = rec.records[i].voltage;
    if (std::isnan(values[i])) {
      CHECK(std::isnan(got));
    } else {
      CHECK(std::memcmp(&got, &values[i], sizeof got) == 0);  // bit for bit
    }
  }
  const auto lines = lines_of(test::read_text(csv));
  REQUIRE(lines.size() == std::size(values) + 1);
  for (std::size_t i = 1; i < lines.size(); ++i) {
    INFO(lines[i]);
    CHECK(fields(lines[i]) == 20);
    CHECK(lines[i].size() < 400);  // "%.4f" of 1e308 alone was 314 characters
  }
  CHECK_THAT(lines[1], Catch::Contains(",1.0000e+308,"));
  CHECK_THAT(lines[5], Catch::Contains(",nan,"));
}

TEST_CASE("telemetry datagrams stay valid JSON within the MTU for extreme values", "[daemon][telemetry]") {
  const std::vector<std::string> names{"lqi"};
  for (const double v : {1e308, -1e308, kInf, kNaN, 1e-300}) {
    daemon::TelemetryItem item;
    item.record = record(3, v);
    item.record.wakeup_latency_us = std::numeric_limits<float>::max();
    char buf[1536];
    const std::size_t n = daemon::encode_telemetry(item, names, buf, sizeof buf);
    INFO("value " << v);
    REQUIRE(n > 0);  // before issue 11: 0 (overflow) for ±1e308, the datagram was not sent
    const auto j = nlohmann::json::parse(std::string_view(buf, n), nullptr, false);
    REQUIRE_FALSE(j.is_discarded());
    const auto& a = j.at("aero2");
    if (std::isfinite(v)) {
      CHECK(a.at("voltage").get<double>() == Approx(v).epsilon(1e-4).margin(1e-4));  // 4 decimals
    } else {
      CHECK_FALSE(a.contains("voltage"));  // JSON has no NaN or inf: left out
    }
  }
}

TEST_CASE("the telemetry socket sending to loopback is bound to loopback", "[daemon][telemetry]") {
  daemon::TelemetryParams p;
  p.host = "127.0.0.1";
  p.port = 9;  // discard; nothing is sent here
  const daemon::TelemetrySender s(p, {"lqi"});
  const std::string src = s.source_address();
  INFO(src);
  CHECK(src.rfind("127.0.0.1:", 0) == 0);  // before: 0.0.0.0:0 until the first datagram, then 0.0.0.0:PORT
  CHECK(src != "127.0.0.1:0");
  p.host = "::1";
  try {
    const daemon::TelemetrySender s6(p, {"lqi"});
    CHECK(s6.source_address().rfind("[::1]:", 0) == 0);
  } catch (const std::runtime_error& e) {
    WARN("no IPv6 loopback here: " << e.what());
  }
}
