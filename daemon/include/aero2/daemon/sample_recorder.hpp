// Recording without loss: every tick's record, written to CSV or to the aero2 binary recording format
// (docs/protocol.md) by a non-RT thread fed through a preallocated lock-free queue.
//
// The RT thread only pushes (offer()). The writer checks that the loop's tick sequence is consecutive while
// a file is open: a gap means samples were lost (the queue was full), which is an error, counted in
// status().lost, reported on stderr when it happens and at exit (aero2d then exits non-zero).
//
// Crash safety (docs/reliability.md): the writer formats whole records (binary records, CSV lines) into its
// own buffer and hands the buffer to write(2) on record boundaries after every batch (every ≤ 20 ms), so a
// killed process leaves at most the records still queued unwritten and at most one torn record at the end;
// fdatasync once a second bounds what a power loss can take. The file is locked (flock) while recorded: a
// second recorder refuses it instead of truncating it. After every write the writer checks that the file
// is still the one it opened and holds exactly what it wrote (O_APPEND, fstat size, st_dev/st_ino against
// the path): a file truncated, replaced or removed under it is an error, reported like lost samples.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <mutex>
#include <string>
#include <vector>

#include "aero2/base/spsc_queue.hpp"
#include "aero2/daemon/worker_thread.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/daemon_config.hpp"

namespace aero2::daemon {

// The binary format: "AERO2REC", u32 version (1), u32 header length N, N bytes of JSON header
// ({"version":1,"record_bytes":R,"base_period_s":..,"controllers":[..],"fields":[{"name","type","offset"}..]}),
// then fixed-size little-endian records of R bytes (layout: BinaryRecord).
struct BinaryRecord {
  std::uint64_t seq;
  std::uint64_t tick;
  double time_s;
  double reference_rad;
  double pitch_rad;
  double truth_pitch_rad;
  double pitch_rate_rad_s;
  double voltage;
  double controller_voltage;
  float wakeup_latency_us;
  float read_us;
  float control_us;
  float write_us;
  std::uint32_t overruns;
  std::uint8_t controller_slot;
  std::uint8_t state;  // rt::LoopState
  std::uint8_t fault;  // hal::FaultCode
  std::uint8_t flags;  // bit 0 controller ran, bit 1 final, bits 2-3 update status
};
static_assert(sizeof(BinaryRecord) == 96, "the binary recording layout is part of the file format");

// Reads a binary recording (tests and tools). Returns every complete record; bytes after the last complete
// record (a recording cut short by a crash) are reported in torn_bytes, not an error. Throws
// std::runtime_error on a malformed file (bad magic, version, header). Not RT-safe.
struct BinaryRecording {
  std::vector<std::string> controllers;
  double base_period_s = 0.0;
  std::vector<BinaryRecord> records;
  std::uint64_t torn_bytes = 0;  // a partial record at the end (0..95 bytes)
  std::uint64_t sequence_breaks =
      0;  // records whose seq is not the previous one's + 1 (lost or foreign data)
};
BinaryRecording read_binary_recording(const std::filesystem::path& path);
// The same from a stream; `name` prefixes the error messages (the fuzz harness feeds memory through it).
BinaryRecording read_binary_recording(std::istream& in, const std::string& name);

class SampleRecorder {
 public:
  struct Status {
    bool active = false;
    std::string path;
    std::string format;
    std::uint64_t written = 0;      // samples written to the current (or last) file
    std::uint64_t lost = 0;         // samples missing from recordings (all files), an error
    std::uint64_t queue_drops = 0;  // RT-side push failures (also while not recording)
    std::string error;              // the last write/open error
  };

  SampleRecorder(const RecordParams& params, std::vector<std::string> controller_names, double base_period_s);
  ~SampleRecorder();

  void start();  // starts the writer thread
  // RT thread (single producer). Real-time safe.
  void offer(const rt::TickRecord& record) noexcept {
    if (!queue_.try_push(record))
      queue_drops_.store(queue_drops_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
  }
  // Opens a file and records from the next sample the writer takes. Throws std::runtime_error when the file
  // cannot be created. Any non-RT thread.
  void begin(const std::filesystem::path& path, RecordFormat format);
  // Flushes and closes the current file. Any non-RT thread.
  void end();
  // Writes everything queued, closes the file and stops the thread. Call after the producer stopped.
  void stop();

  Status status() const;
  // Whether any recording lost a sample or failed to write.
  bool failed() const;
  const RecordParams& params() const noexcept { return params_; }

 private:
  void run() noexcept;
  void write_locked(const rt::TickRecord& record) noexcept;
  // Hands the buffered whole records to write(2), then checks the file (size, identity when check_path).
  void flush_locked(bool check_path) noexcept;
  void fail_locked(const std::string& message) noexcept;  // records the error and stops this recording
  void close_locked() noexcept;

  RecordParams params_;
  std::vector<std::string> controller_names_;
  double base_period_s_;
  base::SpscQueue<rt::TickRecord> queue_;
  WorkerThread thread_;
  std::atomic<bool> stopping_{false};
  int wake_fd_ = -1;  // eventfd: stop() ends the writer's pause
  std::atomic<std::uint64_t> queue_drops_{0};

  mutable std::mutex mutex_;  // file state; never touched by the RT thread
  int fd_ = -1;
  bool regular_ = false;  // size and identity checks apply to regular files only
  dev_t dev_ = 0;         // the file opened (st_dev, st_ino): compared with what the path names
  ino_t ino_ = 0;
  std::uint64_t file_bytes_ = 0;  // bytes this recorder wrote to the file (header included)
  std::vector<char> out_;         // whole records waiting for write(2); capacity fixed in the constructor
  RecordFormat format_ = RecordFormat::csv;
  std::string path_;
  bool has_last_ = false;
  std::uint64_t last_seq_ = 0;
  std::uint64_t written_ = 0;
  std::uint64_t lost_ = 0;
  bool write_failed_ = false;
  std::string error_;
};

}  // namespace aero2::daemon
