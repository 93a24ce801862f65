// Recording without loss: every tick's record, written to CSV or to the aero2 binary recording format
// (docs/protocol.md) by a non-RT thread fed through a preallocated lock-free queue.
//
// The RT thread only pushes (offer()). The writer checks that the loop's tick sequence is consecutive while
// a file is open: a gap means samples were lost (the queue was full), which is an error, counted in
// status().lost, reported on stderr when it happens and at exit (aero2d then exits non-zero).
//
// Nothing on the control path waits for the file (docs/reliability.md, "Recording files"): the writer
// thread alone opens, writes, syncs and closes it. `record` and `record_stop` are requests to that thread
// (request_begin(), request_end(): they return at once with a ticket, outcome() says when it was done and
// how), and status() copies what the writer last published under a lock that is never held across a
// system call. A file that blocks (a FIFO, a hung device) can stall the writer, never the control socket,
// the main thread or the loop.
//
// Which files may be recorded: the final component is opened relative to its folder (openat) with
// O_NOFOLLOW | O_NONBLOCK, so a symbolic link there is refused and a FIFO or device cannot block the open;
// then, before anything is written or truncated, fstat must say a regular file with one link (a hard link
// would let the recording overwrite another name's data). The folder itself (record.directory,
// record.path's parent) comes from the configuration and is trusted, links included; names from clients
// are single components (checked by the command).
//
// Crash safety (docs/reliability.md): the writer formats whole rows (binary records, CSV lines) into its
// own buffer and hands the buffer to write(2) after every batch (every ≤ 20 ms), so a killed process leaves
// at most the rows still queued unwritten and at most one torn row at the end; fdatasync once a second
// bounds what a power loss can take. A short write (the disk is full) is cut back with ftruncate to the last
// whole row, so the file ends on a row boundary and status().written is exactly the rows on disk. The file
// is locked (flock) while recorded: a second recorder refuses it instead of truncating it. After every write
// the writer checks that the file is still the one it opened and holds exactly what it wrote (O_APPEND,
// fstat size, st_dev/st_ino against the name in its folder): a file truncated, replaced or removed under it
// is an error, reported like lost samples.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <iosfwd>
#include <mutex>
#include <optional>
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
    std::uint64_t written = 0;      // whole rows on disk in the current (or last) file
    std::uint64_t lost = 0;         // samples missing from recordings (all files), an error
    std::uint64_t queue_drops = 0;  // RT-side push failures (also while not recording)
    std::string error;              // the last write/open error
  };

  // With params.path set, opens it here on the calling thread (start-up, before the loop runs; the open
  // cannot block: O_NONBLOCK) and throws std::runtime_error when it may not or cannot be recorded.
  SampleRecorder(const RecordParams& params, std::vector<std::string> controller_names, double base_period_s);
  ~SampleRecorder();

  void start();  // starts the writer thread
  // RT thread (single producer). Real-time safe.
  void offer(const rt::TickRecord& record) noexcept {
    if (!queue_.try_push(record))
      queue_drops_.store(queue_drops_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
  }
  // Asks the writer to record into `name` in `directory` (created first when create_directory) from the
  // next sample it takes; the current file is closed once the new one is open (it stays when the new one is
  // refused). `name` must be a single path component. Never blocks: returns a ticket for outcome(), or 0
  // when kMaxPendingRequests requests already wait. Any non-RT thread.
  std::uint64_t request_begin(const std::filesystem::path& directory, const std::string& name,
                              RecordFormat format, bool create_directory);
  // Asks the writer to flush and close the current file. Never blocks; ticket or 0 as request_begin().
  std::uint64_t request_end();
  // nullopt while the writer has not carried out request `ticket`; then "" (done) or the error.
  std::optional<std::string> outcome(std::uint64_t ticket) const;
  // Opens `path` now on the calling thread; only before start() (start-up, tests). Throws
  // std::runtime_error when the file is refused, std::logic_error when the writer thread runs.
  void begin(const std::filesystem::path& path, RecordFormat format);
  // Writes everything queued, carries out the waiting requests, closes the file and stops the thread. Call
  // after the producer stopped.
  void stop();

  // What the writer last published (after every batch, ≤ 20 ms old). Never waits for the file.
  Status status() const;
  // Whether any recording lost a sample or failed to write.
  bool failed() const;
  const RecordParams& params() const noexcept { return params_; }

  static constexpr std::size_t kMaxPendingRequests = 8;

 private:
  struct Request {
    bool begin = false;  // false: end
    std::filesystem::path directory;
    std::string name;
    RecordFormat format = RecordFormat::csv;
    bool create_directory = false;
    std::uint64_t ticket = 0;
  };

  // All below marked "writer" run on the writer thread only (or on the caller before start(), after
  // stop()): the file and its buffers need no lock.
  void run() noexcept;
  void carry_out_requests() noexcept;       // writer
  std::string open_file(const Request& r);  // writer: "" or why the file was refused (throws bad_alloc)
  void write_row(const rt::TickRecord& record) noexcept;  // writer
  // Writer: hands the buffered whole rows to write(2) (a torn tail is cut back to the last whole row), then
  // checks the file (size, identity when check_path).
  void flush(bool check_path) noexcept;
  void fail(const std::string& message) noexcept;  // writer: records the error and stops this recording
  void close_file() noexcept;                      // writer
  void close_fds() noexcept;                       // writer
  void publish() noexcept;                         // writer: copies the status for status()

  RecordParams params_;
  std::vector<std::string> controller_names_;
  double base_period_s_;
  base::SpscQueue<rt::TickRecord> queue_;
  WorkerThread thread_;
  std::atomic<bool> stopping_{false};
  int wake_fd_ = -1;  // eventfd: a request or stop() ends the writer's pause
  std::atomic<std::uint64_t> queue_drops_{0};

  // Shared with the control path; held only to copy these, never across a system call.
  mutable std::mutex shared_mutex_;
  Status published_;
  bool published_failed_ = false;
  std::deque<Request> requests_;
  std::uint64_t next_ticket_ = 0;
  std::uint64_t done_ticket_ = 0;  // every request up to this one has been carried out
  std::deque<std::pair<std::uint64_t, std::string>> outcomes_;  // the last few (ticket, error)

  // Writer state.
  int dir_fd_ = -1;  // O_PATH descriptor of the file's folder: the name is checked relative to it
  int fd_ = -1;
  dev_t dev_ = 0;  // the file opened (st_dev, st_ino): compared with what its name in the folder is
  ino_t ino_ = 0;
  std::uint64_t file_bytes_ = 0;       // whole bytes this recorder wrote to the file (header included)
  std::vector<char> out_;              // whole rows waiting for write(2); capacity fixed in the constructor
  std::vector<std::size_t> row_ends_;  // offset in out_ after each buffered row
  RecordFormat format_ = RecordFormat::csv;
  std::string path_;
  std::string name_;  // the final component, in dir_fd_
  bool has_last_ = false;
  std::uint64_t last_seq_ = 0;
  std::uint64_t written_ = 0;  // whole rows on disk
  std::uint64_t lost_ = 0;
  bool write_failed_ = false;
  std::string error_;
};

}  // namespace aero2::daemon
