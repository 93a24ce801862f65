#include "aero2/daemon/sample_recorder.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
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
constexpr int kMaxHeaderDepth = 16;           // the writer's header nests 3 levels
constexpr std::size_t kMaxRecordChars = 512;  // a CSV line with every number at its widest is < 400
constexpr std::size_t kBufferBytes = std::size_t{64} * 1024;  // ≥ a batch of 256 binary records (24 KiB)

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

const char* file_kind(mode_t mode) {
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  if (S_ISDIR(mode)) return "a folder";
  return "not a regular file";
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
  row_ends_.reserve(kBufferBytes / 32);  // a row is ≥ 60 bytes (CSV) or 96 (binary)
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) throw std::runtime_error(std::string("record: eventfd: ") + std::strerror(errno));
  if (params_.path.empty()) return;
  try {
    begin(params_.path, params_.format);
  } catch (...) {
    ::close(wake_fd_);  // no destructor runs for a constructor that throws
    throw;
  }
}

SampleRecorder::~SampleRecorder() {
  stop();
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

void SampleRecorder::start() {
  thread_.start("aero2-recorder", [this] { run(); });
}

void SampleRecorder::begin(const std::filesystem::path& path, RecordFormat format) {
  if (thread_.running()) throw std::logic_error("SampleRecorder::begin() after start(): use request_begin()");
  Request r;
  r.begin = true;
  r.directory = path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path();
  r.name = path.filename().string();
  r.format = format;
  const std::string error = open_file(r);
  publish();
  if (!error.empty()) throw std::runtime_error(error);
}

std::uint64_t SampleRecorder::request_begin(const std::filesystem::path& directory, const std::string& name,
                                            RecordFormat format, bool create_directory) {
  std::uint64_t ticket = 0;
  {
    const std::lock_guard lock(shared_mutex_);
    if (requests_.size() >= kMaxPendingRequests) return 0;
    ticket = ++next_ticket_;
    requests_.push_back(Request{true, directory, name, format, create_directory, ticket});
  }
  const std::uint64_t one = 1;
  (void)!::write(wake_fd_, &one, sizeof one);  // an eventfd write never blocks (EFD_NONBLOCK)
  return ticket;
}

std::uint64_t SampleRecorder::request_end() {
  std::uint64_t ticket = 0;
  {
    const std::lock_guard lock(shared_mutex_);
    if (requests_.size() >= kMaxPendingRequests) return 0;
    ticket = ++next_ticket_;
    Request r;
    r.ticket = ticket;
    requests_.push_back(std::move(r));
  }
  const std::uint64_t one = 1;
  (void)!::write(wake_fd_, &one, sizeof one);
  return ticket;
}

std::optional<std::string> SampleRecorder::outcome(std::uint64_t ticket) const {
  const std::lock_guard lock(shared_mutex_);
  if (ticket == 0 || ticket > done_ticket_) return std::nullopt;
  for (const auto& [t, error] : outcomes_)
    if (t == ticket) return error;
  return std::string();  // carried out long ago; its outcome is no longer kept
}

void SampleRecorder::carry_out_requests() noexcept {
  for (;;) {
    Request r;
    {
      const std::lock_guard lock(shared_mutex_);
      if (requests_.empty()) return;
      r = std::move(requests_.front());
      requests_.pop_front();
    }
    std::string error;
    if (r.begin) {
      try {
        error = open_file(r);
      } catch (const std::exception& e) {
        error = std::string("record: ") + e.what();
      }
    } else {
      close_file();
    }
    publish();
    const std::lock_guard lock(shared_mutex_);
    done_ticket_ = r.ticket;
    outcomes_.emplace_back(r.ticket, std::move(error));
    if (outcomes_.size() > 2 * kMaxPendingRequests) outcomes_.pop_front();
  }
}

std::string SampleRecorder::open_file(const Request& r) {
  const std::string shown = (r.directory / r.name).string();
  try {
    if (r.name.empty() || r.name == "." || r.name == ".." || r.name.find('/') != std::string::npos)
      return "record: " + shown + ": not a file name";
    if (r.create_directory) {
      std::error_code ec;
      std::filesystem::create_directories(r.directory, ec);
      if (ec) return "cannot create the folder " + r.directory.string() + ": " + ec.message();
    }
  } catch (const std::exception& e) {
    return std::string("record: ") + e.what();
  }
  // The folder is the configuration's (trusted, links included); only the final component is checked.
  const int dir = ::open(r.directory.c_str(), O_PATH | O_DIRECTORY | O_CLOEXEC);
  if (dir < 0) return "record: cannot create " + shown + ": " + std::strerror(errno);
  const auto refuse = [&](int fd, const std::string& why) {
    if (fd >= 0) ::close(fd);
    ::close(dir);
    return "record: " + shown + ": " + why;
  };
  struct stat target {};
  if (::fstatat(dir, r.name.c_str(), &target, AT_SYMLINK_NOFOLLOW) == 0) {
    // Refused before the open where possible: opening a device can have effects of its own. (A file swapped
    // in between is caught by O_NOFOLLOW and the fstat after the open.)
    if (S_ISLNK(target.st_mode))
      return refuse(-1, "is a symbolic link: refused (recordings are never written through a link)");
    if (!S_ISREG(target.st_mode))
      return refuse(-1, std::string("is ") + file_kind(target.st_mode) + ", not a regular file: refused");
    // Recording again into the current file: this recorder's own lock must not refuse it.
    if (fd_ >= 0 && target.st_dev == dev_ && target.st_ino == ino_) close_file();
  }
  // No O_TRUNC: the checks and the lock decide first whether this file may be emptied. O_APPEND: if anyone
  // truncates the file anyway, our writes land at its new end and the size check notices. O_NONBLOCK: a
  // FIFO without a reader fails (ENXIO) instead of blocking, one with a reader is refused below.
  const int fd =
      ::openat(dir, r.name.c_str(),
               O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK | O_NOCTTY, 0644);
  if (fd < 0) {
    const int err = errno;
    if (err == ELOOP)
      return refuse(-1, "is a symbolic link: refused (recordings are never written through a link)");
    if (err == ENXIO) return refuse(-1, "is a FIFO or socket, not a regular file: refused");
    ::close(dir);
    return "record: cannot create " + shown + ": " + std::strerror(err);
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0) return refuse(fd, std::strerror(errno));
  if (!S_ISREG(st.st_mode)) {
    return refuse(fd, std::string("is ") + file_kind(st.st_mode) + ", not a regular file: refused");
  }
  if (st.st_nlink > 1) {
    return refuse(fd, "has " + std::to_string(st.st_nlink) +
                          " hard links: refused (truncating it would overwrite another name's data)");
  }
  // Regular files never block: writes on the writer thread are ordinary blocking writes.
  (void)::fcntl(fd, F_SETFL, O_APPEND);
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    return refuse(fd, err == EWOULDBLOCK ? std::string("is being recorded by another process")
                                         : "cannot lock: " + std::string(std::strerror(err)));
  }
  if (::ftruncate(fd, 0) != 0) {
    const int err = errno;
    ::close(fd);
    ::close(dir);
    return "record: cannot truncate " + shown + ": " + std::strerror(err);
  }
  std::string header;
  if (r.format == RecordFormat::csv) {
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
  // The header is on disk, whole, before the first row; a file that cannot take it is left empty.
  std::size_t done = 0;
  while (done < header.size()) {
    const ssize_t n = ::write(fd, header.data() + done, header.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : ENOSPC;
      (void)::ftruncate(fd, 0);
      ::close(fd);
      ::close(dir);
      return "record: writing " + shown + " failed: " + std::strerror(err);
    }
    done += static_cast<std::size_t>(n);
  }
  close_file();  // the previous recording ends where the new one starts
  dir_fd_ = dir;
  fd_ = fd;
  dev_ = st.st_dev;
  ino_ = st.st_ino;
  file_bytes_ = header.size();
  format_ = r.format;
  path_ = shown;
  name_ = r.name;
  has_last_ = false;
  written_ = 0;
  out_.clear();
  row_ends_.clear();
  return "";
}

void SampleRecorder::close_fds() noexcept {
  if (fd_ >= 0) ::close(fd_);
  if (dir_fd_ >= 0) ::close(dir_fd_);
  fd_ = -1;
  dir_fd_ = -1;
}

void SampleRecorder::fail(const std::string& message) noexcept {
  write_failed_ = true;
  error_ = message;
  spdlog::error("{}; recording stopped", error_);
  out_.clear();
  row_ends_.clear();
  close_fds();
}

void SampleRecorder::flush(bool check_path) noexcept {
  if (fd_ < 0) return;
  std::size_t done = 0;
  while (done < out_.size()) {
    const ssize_t n = ::write(fd_, out_.data() + done, out_.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : ENOSPC;
      // A short write (disk full) took part of a row: cut the file back to the last whole row, so that it
      // ends on a row boundary and `written` counts exactly the rows on disk.
      const auto whole = std::upper_bound(row_ends_.begin(), row_ends_.end(), done) - row_ends_.begin();
      const std::size_t kept = whole > 0 ? row_ends_[static_cast<std::size_t>(whole) - 1] : 0;
      std::string cut;
      if (done > kept && ::ftruncate(fd_, static_cast<off_t>(file_bytes_ + kept)) != 0)
        cut = std::string("; the torn last row could not be removed: ") + std::strerror(errno);
      written_ += static_cast<std::uint64_t>(whole);
      file_bytes_ += kept;
      fail("record: writing " + path_ + " failed: " + std::strerror(err) + cut);
      return;
    }
    done += static_cast<std::size_t>(n);
  }
  file_bytes_ += done;
  written_ += row_ends_.size();
  out_.clear();
  row_ends_.clear();
  struct stat st {};
  if (::fstat(fd_, &st) == 0 && static_cast<std::uint64_t>(st.st_size) != file_bytes_) {
    fail("record: " + path_ + " was truncated or written by another process (" + std::to_string(st.st_size) +
         " bytes, " + std::to_string(file_bytes_) + " written)");
    return;
  }
  if (!check_path) return;
  struct stat named {};
  if (::fstatat(dir_fd_, name_.c_str(), &named, AT_SYMLINK_NOFOLLOW) != 0) {
    fail("record: " + path_ + " was removed while recording: " + std::strerror(errno));
  } else if (named.st_dev != dev_ || named.st_ino != ino_) {
    fail("record: " + path_ + " was replaced by another file while recording");
  }
}

void SampleRecorder::close_file() noexcept {
  if (fd_ < 0) return;
  flush(true);
  if (fd_ < 0) return;  // the flush failed and closed it
  if (::close(fd_) != 0 && !write_failed_) {
    write_failed_ = true;
    error_ = "record: writing " + path_ + " failed: " + std::strerror(errno);
    spdlog::error("{}", error_);
  }
  fd_ = -1;
  close_fds();
}

void SampleRecorder::write_row(const rt::TickRecord& r) noexcept {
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
    flush(false);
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
      fail("record: a CSV line for loop seq " + std::to_string(r.seq) + " does not fit " +
           std::to_string(sizeof line) + " bytes");
      return;
    }
    out_.insert(out_.end(), line, line + n);
  } else {
    const BinaryRecord b = to_binary(r);
    const char* bytes = reinterpret_cast<const char*>(&b);
    out_.insert(out_.end(), bytes, bytes + sizeof b);
  }
  row_ends_.push_back(out_.size());  // a row counts as written once write(2) took all of it
}

void SampleRecorder::publish() noexcept {
  try {
    const std::lock_guard lock(shared_mutex_);
    published_.active = fd_ >= 0;
    if (published_.path != path_) published_.path = path_;
    published_.format = format_ == RecordFormat::csv ? "csv" : "binary";
    published_.written = written_;
    published_.lost = lost_;
    if (published_.error != error_) published_.error = error_;
    published_failed_ = lost_ > 0 || write_failed_;
  } catch (...) {
    // An allocation failure leaves the previous status; the next publish tries again.
  }
}

void SampleRecorder::run() noexcept {
  rt::TickRecord r;
  timespec last_sync{};
  clock_gettime(CLOCK_MONOTONIC, &last_sync);
  for (;;) {
    carry_out_requests();
    bool any = false;
    // Batches of at most 256 rows, then the requests again: a `record` waits at most one batch.
    for (int i = 0; i < 256 && queue_.try_pop(r); ++i) {
      write_row(r);
      any = true;
    }
    timespec now{};
    clock_gettime(CLOCK_MONOTONIC, &now);
    const bool second = now.tv_sec - last_sync.tv_sec >= 1;
    // Every batch reaches the kernel: a killed process loses only what is still queued.
    if (any || second) flush(second);
    if (second && fd_ >= 0) {
      ::fdatasync(fd_);  // a power loss loses at most about a second
      last_sync = now;
    }
    publish();
    if (!any) {
      if (stopping_.load(std::memory_order_acquire)) {
        carry_out_requests();
        while (queue_.try_pop(r)) write_row(r);
        close_file();
        publish();
        return;
      }
      pollfd wake{wake_fd_, POLLIN, 0};
      if (::poll(&wake, 1, 20) > 0) {  // 20 ms: batches of 10 records; the queue holds 32 s
        std::uint64_t v = 0;
        (void)!::read(wake_fd_, &v, sizeof v);
      }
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
    return;
  }
  // No writer thread (never started, or already stopped): this thread is the writer now.
  carry_out_requests();
  rt::TickRecord r;
  while (queue_.try_pop(r)) write_row(r);
  close_file();
  publish();
}

SampleRecorder::Status SampleRecorder::status() const {
  const std::lock_guard lock(shared_mutex_);
  Status s = published_;
  s.queue_drops = queue_drops_.load(std::memory_order_relaxed);
  return s;
}

bool SampleRecorder::failed() const {
  const std::lock_guard lock(shared_mutex_);
  return published_failed_;
}

}  // namespace aero2::daemon
