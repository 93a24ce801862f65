#include "aero2/daemon/sample_recorder.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "aero2/base/json_depth.hpp"
#include "aero2/base/log.hpp"
#include "aero2/daemon/bounded_number.hpp"

namespace aero2::daemon {

namespace {

constexpr double kRadToDeg = 180.0 / 3.141592653589793;
constexpr char kMagic[8] = {'A', 'E', 'R', 'O', '2', 'R', 'E', 'C'};
constexpr std::uint32_t kVersion = 1;
constexpr std::uint32_t kMaxHeaderBytes = 1U << 20;
constexpr int kMaxHeaderDepth = 16;              // the writer's header nests 3 levels
constexpr std::size_t kMaxRecordChars = 512;     // a CSV line with every number at its widest is < 400
constexpr std::size_t kBufferBytes = 64 * 1024;  // ≥ a batch of 256 binary records (24 KiB)

BinaryRecord to_binary(const rt::TickRecord& r) {
  const rt::Sample& s = r.sample;
  BinaryRecord b{};
  b.seq = r.seq;
  b.tick = s.tick;
  b.time_s = s.time_s;
  b.reference_rad = s.reference_rad;
  b.pitch_rad = s.pitch_rad;
  b.truth_pitch_rad = s.truth_pitch_rad;
  b.pitch_rate_rad_s = s.pitch_rate_rad_s;
  b.voltage = s.voltage;
  b.controller_voltage = s.controller_voltage;
  b.wakeup_latency_us = r.wakeup_latency_us;
  b.read_us = s.read_us;
  b.control_us = s.control_us;
  b.write_us = s.write_us;
  b.overruns = static_cast<std::uint32_t>(r.overruns);
  b.controller_slot = s.controller_slot;
  b.state = static_cast<std::uint8_t>(s.state);
  b.fault = static_cast<std::uint8_t>(s.fault);
  b.flags = static_cast<std::uint8_t>((s.controller_ran ? 1U : 0U) | (r.final ? 2U : 0U) |
                                      (static_cast<unsigned>(s.update_status) << 2U) |
                                      (s.safety_limited ? 16U : 0U));
  return b;
}

std::string binary_header(const std::vector<std::string>& controllers, double period) {
  nlohmann::json fields = nlohmann::json::array();
  auto field = [&](const char* name, const char* type, std::size_t offset) {
    fields.push_back({{"name", name}, {"type", type}, {"offset", offset}});
  };
  field("seq", "u64", offsetof(BinaryRecord, seq));
  field("tick", "u64", offsetof(BinaryRecord, tick));
  field("time_s", "f64", offsetof(BinaryRecord, time_s));
  field("reference_rad", "f64", offsetof(BinaryRecord, reference_rad));
  field("pitch_rad", "f64", offsetof(BinaryRecord, pitch_rad));
  field("truth_pitch_rad", "f64", offsetof(BinaryRecord, truth_pitch_rad));
  field("pitch_rate_rad_s", "f64", offsetof(BinaryRecord, pitch_rate_rad_s));
  field("voltage", "f64", offsetof(BinaryRecord, voltage));
  field("controller_voltage", "f64", offsetof(BinaryRecord, controller_voltage));
  field("wakeup_latency_us", "f32", offsetof(BinaryRecord, wakeup_latency_us));
  field("read_us", "f32", offsetof(BinaryRecord, read_us));
  field("control_us", "f32", offsetof(BinaryRecord, control_us));
  field("write_us", "f32", offsetof(BinaryRecord, write_us));
  field("overruns", "u32", offsetof(BinaryRecord, overruns));
  field("controller_slot", "u8", offsetof(BinaryRecord, controller_slot));
  field("state", "u8", offsetof(BinaryRecord, state));
  field("fault", "u8", offsetof(BinaryRecord, fault));
  field("flags", "u8", offsetof(BinaryRecord, flags));
  nlohmann::json header{
      {"version", kVersion},        {"record_bytes", sizeof(BinaryRecord)},       {"base_period_s", period},
      {"controllers", controllers}, {"states", {"disarmed", "armed", "faulted"}}, {"fields", fields}};
  return header.dump();
}

}  // namespace

BinaryRecording read_binary_recording(std::istream& in, const std::string& name) {
  char magic[8];
  std::uint32_t version = 0;
  std::uint32_t header_len = 0;
  in.read(magic, 8);
  in.read(reinterpret_cast<char*>(&version), 4);
  in.read(reinterpret_cast<char*>(&header_len), 4);
  if (!in || std::memcmp(magic, kMagic, 8) != 0) throw std::runtime_error(name + ": not an aero2 recording");
  if (version != kVersion)
    throw std::runtime_error(name + ": unsupported version " + std::to_string(version));
  if (header_len > kMaxHeaderBytes) throw std::runtime_error(name + ": header too large");
  std::string text(header_len, '\0');
  in.read(text.data(), header_len);
  if (!in) throw std::runtime_error(name + ": truncated header");
  // nlohmann recurses per nesting level: bound the depth before parsing a hostile header.
  if (base::json_nesting_depth(text, kMaxHeaderDepth) > kMaxHeaderDepth)
    throw std::runtime_error(name + ": bad header (nested deeper than " + std::to_string(kMaxHeaderDepth) +
                             ")");
  const auto header = nlohmann::json::parse(text, nullptr, false);
  const auto bad = [&](const char* what) { return std::runtime_error(name + ": bad header: " + what); };
  if (header.is_discarded() || !header.is_object()) throw bad("not a JSON object");
  const auto rb = header.find("record_bytes");
  if (rb == header.end() || !rb->is_number_unsigned() || rb->get<std::uint64_t>() != sizeof(BinaryRecord))
    throw bad("record_bytes is not 96");
  BinaryRecording out;
  const auto period = header.find("base_period_s");
  if (period != header.end()) {
    if (!period->is_number()) throw bad("base_period_s is not a number");
    out.base_period_s = period->get<double>();
  }
  const auto controllers = header.find("controllers");
  if (controllers == header.end() || !controllers->is_array()) throw bad("controllers is not a list");
  for (const auto& c : *controllers) {
    if (!c.is_string()) throw bad("controllers holds a non-string");
    out.controllers.push_back(c.get<std::string>());
  }
  BinaryRecord r{};
  while (in.read(reinterpret_cast<char*>(&r), sizeof r)) {
    if (!out.records.empty() && r.seq != out.records.back().seq + 1) ++out.sequence_breaks;
    out.records.push_back(r);
  }
  out.torn_bytes = static_cast<std::uint64_t>(in.gcount());
  return out;
}

BinaryRecording read_binary_recording(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot open");
  return read_binary_recording(in, path.string());
}

SampleRecorder::SampleRecorder(const RecordParams& params, std::vector<std::string> controller_names,
                               double base_period_s)
    : params_(params),
      controller_names_(std::move(controller_names)),
      base_period_s_(base_period_s),
      queue_(static_cast<std::size_t>(params.queue_capacity)) {
  out_.reserve(kBufferBytes);
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) throw std::runtime_error(std::string("record: eventfd: ") + std::strerror(errno));
  if (!params_.path.empty()) begin(params_.path, params_.format);
}

SampleRecorder::~SampleRecorder() {
  stop();
  std::lock_guard lock(mutex_);
  close_locked();
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

void SampleRecorder::start() {
  thread_.start("aero2-recorder", [this] { run(); });
}

void SampleRecorder::begin(const std::filesystem::path& path, RecordFormat format) {
  std::lock_guard lock(mutex_);
  // Recording again into the current file: this recorder's own lock must not refuse it.
  if (fd_ >= 0 && path.string() == path_) close_locked();
  // No O_TRUNC: the lock decides first whether this file may be emptied. O_APPEND: if anyone truncates the
  // file anyway, our writes land at its new end and the size check below notices.
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error("record: cannot create " + path.string() + ": " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int err = errno;
    ::close(fd);
    throw std::runtime_error("record: " + path.string() + ": " + std::strerror(err));
  }
  const bool regular = S_ISREG(st.st_mode);
  if (regular) {
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int err = errno;
      ::close(fd);
      throw std::runtime_error("record: " + path.string() +
                               (err == EWOULDBLOCK ? std::string(" is being recorded by another process")
                                                   : ": cannot lock: " + std::string(std::strerror(err))));
    }
    if (::ftruncate(fd, 0) != 0) {
      const int err = errno;
      ::close(fd);
      throw std::runtime_error("record: cannot truncate " + path.string() + ": " + std::strerror(err));
    }
  }
  std::string header;
  if (format == RecordFormat::csv) {
    header =
        "seq,tick,t_s,reference_deg,pitch_measured_deg,pitch_true_deg,voltage_v,controller_voltage_v,"
        "controller,"
        "state,fault,update,controller_ran,wakeup_latency_us,read_us,control_us,write_us,overruns,final,"
        "safety_limited\n";
  } else {
    const std::string json = binary_header(controller_names_, base_period_s_);
    const auto len = static_cast<std::uint32_t>(json.size());
    header.append(kMagic, 8);
    header.append(reinterpret_cast<const char*>(&kVersion), 4);
    header.append(reinterpret_cast<const char*>(&len), 4);
    header.append(json);
  }
  close_locked();
  fd_ = fd;
  regular_ = regular;
  dev_ = st.st_dev;
  ino_ = st.st_ino;
  file_bytes_ = 0;
  format_ = format;
  path_ = path.string();
  has_last_ = false;
  written_ = 0;
  out_.assign(header.begin(), header.end());
  flush_locked(false);  // the header is on disk before the first record
  if (fd_ < 0) throw std::runtime_error(error_);
}

void SampleRecorder::end() {
  std::lock_guard lock(mutex_);
  close_locked();
}

void SampleRecorder::fail_locked(const std::string& message) noexcept {
  write_failed_ = true;
  error_ = message;
  spdlog::error("{}; recording stopped", error_);
  out_.clear();
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void SampleRecorder::flush_locked(bool check_path) noexcept {
  if (fd_ < 0) return;
  std::size_t done = 0;
  while (done < out_.size()) {
    const ssize_t n = ::write(fd_, out_.data() + done, out_.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      // A short write (disk full) leaves a torn record at the end, which the reader reports; nothing after
      // it.
      file_bytes_ += done;
      fail_locked("record: writing " + path_ + " failed: " + std::strerror(n < 0 ? errno : ENOSPC));
      return;
    }
    done += static_cast<std::size_t>(n);
  }
  file_bytes_ += done;
  out_.clear();
  if (!regular_) return;
  struct stat st {};
  if (::fstat(fd_, &st) == 0 && static_cast<std::uint64_t>(st.st_size) != file_bytes_) {
    fail_locked("record: " + path_ + " was truncated or written by another process (" +
                std::to_string(st.st_size) + " bytes, " + std::to_string(file_bytes_) + " written)");
    return;
  }
  if (!check_path) return;
  struct stat named {};
  if (::stat(path_.c_str(), &named) != 0) {
    fail_locked("record: " + path_ + " was removed while recording: " + std::strerror(errno));
  } else if (named.st_dev != dev_ || named.st_ino != ino_) {
    fail_locked("record: " + path_ + " was replaced by another file while recording");
  }
}

void SampleRecorder::close_locked() noexcept {
  if (fd_ < 0) return;
  flush_locked(true);
  if (fd_ < 0) return;  // the flush failed and closed it
  if (::close(fd_) != 0 && !write_failed_) {
    write_failed_ = true;
    error_ = "record: writing " + path_ + " failed: " + std::strerror(errno);
    spdlog::error("{}", error_);
  }
  fd_ = -1;
}

void SampleRecorder::write_locked(const rt::TickRecord& r) noexcept {
  if (fd_ < 0) return;
  if (has_last_ && r.seq != last_seq_ + 1) {
    const std::uint64_t gap = r.seq - last_seq_ - 1;
    lost_ += gap;
    // The recorder thread (not the RT thread) logs: the loop only counted the drop into the queue's gap.
    spdlog::error("recording {} lost {} samples before loop seq {} (queue full)", path_, gap, r.seq);
  }
  has_last_ = true;
  last_seq_ = r.seq;
  if (out_.size() + kMaxRecordChars > kBufferBytes) {
    flush_locked(false);
    if (fd_ < 0) return;
  }
  if (format_ == RecordFormat::csv) {
    const rt::Sample& s = r.sample;
    const char* controller =
        s.controller_slot < controller_names_.size() ? controller_names_[s.controller_slot].c_str() : "?";
    char num[6][kBoundedNumberChars];
    const double values[6] = {
        s.time_s,  s.reference_rad * kRadToDeg, s.pitch_rad * kRadToDeg, s.truth_pitch_rad * kRadToDeg,
        s.voltage, s.controller_voltage};
    const int precision[6] = {3, 4, 4, 5, 4, 4};
    for (int i = 0; i < 6; ++i) format_bounded_number(num[i], sizeof num[i], values[i], precision[i]);
    char line[kMaxRecordChars];
    const int n = std::snprintf(
        line, sizeof line, "%llu,%llu,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%d,%.2f,%.2f,%.2f,%.2f,%llu,%d,%d\n",
        static_cast<unsigned long long>(r.seq), static_cast<unsigned long long>(s.tick), num[0], num[1],
        num[2], num[3], num[4], num[5], controller, rt::to_string(s.state), hal::to_string(s.fault),
        ctl::to_string(s.update_status), s.controller_ran ? 1 : 0, static_cast<double>(r.wakeup_latency_us),
        static_cast<double>(s.read_us), static_cast<double>(s.control_us), static_cast<double>(s.write_us),
        static_cast<unsigned long long>(r.overruns), r.final ? 1 : 0, s.safety_limited ? 1 : 0);
    if (n < 0 || static_cast<std::size_t>(n) >= sizeof line) {
      fail_locked("record: a CSV line for loop seq " + std::to_string(r.seq) + " does not fit " +
                  std::to_string(sizeof line) + " bytes");
      return;
    }
    out_.insert(out_.end(), line, line + n);
  } else {
    const BinaryRecord b = to_binary(r);
    const char* bytes = reinterpret_cast<const char*>(&b);
    out_.insert(out_.end(), bytes, bytes + sizeof b);
  }
  ++written_;
}

void SampleRecorder::run() noexcept {
  rt::TickRecord r;
  timespec last_sync{};
  clock_gettime(CLOCK_MONOTONIC, &last_sync);
  for (;;) {
    bool any = false;
    {
      std::lock_guard lock(mutex_);
      // Batches of at most 256 so that begin()/status() never wait long for the lock.
      for (int i = 0; i < 256 && queue_.try_pop(r); ++i) {
        write_locked(r);
        any = true;
      }
      timespec now{};
      clock_gettime(CLOCK_MONOTONIC, &now);
      const bool second = now.tv_sec - last_sync.tv_sec >= 1;
      // Every batch reaches the kernel: a killed process loses only what is still queued.
      if (any || second) flush_locked(second);
      if (second && fd_ >= 0) {
        ::fdatasync(fd_);  // a power loss loses at most about a second
        last_sync = now;
      }
    }
    if (!any) {
      if (stopping_.load(std::memory_order_acquire)) {
        std::lock_guard lock(mutex_);
        while (queue_.try_pop(r)) write_locked(r);
        flush_locked(true);
        return;
      }
      pollfd wake{wake_fd_, POLLIN, 0};
      ::poll(&wake, 1, 20);  // 20 ms: batches of 10 records; the queue holds 32 s
    }
  }
}

void SampleRecorder::stop() {
  if (thread_.running()) {
    stopping_.store(true, std::memory_order_release);
    const std::uint64_t one = 1;
    (void)!::write(wake_fd_, &one, sizeof one);  // ends the pause at once
    thread_.boost();
    thread_.join();
  }
  std::lock_guard lock(mutex_);
  close_locked();
}

SampleRecorder::Status SampleRecorder::status() const {
  std::lock_guard lock(mutex_);
  Status s;
  s.active = fd_ >= 0;
  s.path = path_;
  s.format = format_ == RecordFormat::csv ? "csv" : "binary";
  s.written = written_;
  s.lost = lost_;
  s.queue_drops = queue_drops_.load(std::memory_order_relaxed);
  s.error = error_;
  return s;
}

bool SampleRecorder::failed() const {
  std::lock_guard lock(mutex_);
  return lost_ > 0 || write_failed_;
}

}  // namespace aero2::daemon
