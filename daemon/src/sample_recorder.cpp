#include "aero2/daemon/sample_recorder.hpp"

#include <poll.h>
#include <sys/eventfd.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace aero2::daemon {

namespace {

constexpr double kRadToDeg = 180.0 / 3.141592653589793;
constexpr char kMagic[8] = {'A', 'E', 'R', 'O', '2', 'R', 'E', 'C'};
constexpr std::uint32_t kVersion = 1;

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
                                      (static_cast<unsigned>(s.update_status) << 2U));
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

BinaryRecording read_binary_recording(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot open");
  char magic[8];
  std::uint32_t version = 0;
  std::uint32_t header_len = 0;
  in.read(magic, 8);
  in.read(reinterpret_cast<char*>(&version), 4);
  in.read(reinterpret_cast<char*>(&header_len), 4);
  if (!in || std::memcmp(magic, kMagic, 8) != 0)
    throw std::runtime_error(path.string() + ": not an aero2 recording");
  if (version != kVersion)
    throw std::runtime_error(path.string() + ": unsupported version " + std::to_string(version));
  if (header_len > (1U << 20)) throw std::runtime_error(path.string() + ": header too large");
  std::string text(header_len, '\0');
  in.read(text.data(), header_len);
  if (!in) throw std::runtime_error(path.string() + ": truncated header");
  const auto header = nlohmann::json::parse(text, nullptr, false);
  if (header.is_discarded() || !header.is_object() ||
      header.value("record_bytes", 0U) != sizeof(BinaryRecord)) {
    throw std::runtime_error(path.string() + ": bad header");
  }
  BinaryRecording out;
  out.base_period_s = header.value("base_period_s", 0.0);
  for (const auto& c : header.at("controllers")) out.controllers.push_back(c.get<std::string>());
  BinaryRecord r{};
  while (in.read(reinterpret_cast<char*>(&r), sizeof r)) out.records.push_back(r);
  if (in.gcount() != 0) throw std::runtime_error(path.string() + ": truncated record");
  return out;
}

SampleRecorder::SampleRecorder(const RecordParams& params, std::vector<std::string> controller_names,
                               double base_period_s)
    : params_(params),
      controller_names_(std::move(controller_names)),
      base_period_s_(base_period_s),
      queue_(static_cast<std::size_t>(params.queue_capacity)) {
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
  std::FILE* f = std::fopen(path.c_str(), format == RecordFormat::csv ? "w" : "wb");
  if (f == nullptr) {
    throw std::runtime_error("record: cannot create " + path.string() + ": " + std::strerror(errno));
  }
  std::setvbuf(f, nullptr, _IOFBF, 1 << 20);
  if (format == RecordFormat::csv) {
    std::fputs(
        "seq,tick,t_s,reference_deg,pitch_measured_deg,pitch_true_deg,voltage_v,controller_voltage_v,"
        "controller,"
        "state,fault,update,controller_ran,wakeup_latency_us,read_us,control_us,write_us,overruns,final\n",
        f);
  } else {
    const std::string header = binary_header(controller_names_, base_period_s_);
    const auto len = static_cast<std::uint32_t>(header.size());
    std::fwrite(kMagic, 1, 8, f);
    std::fwrite(&kVersion, 4, 1, f);
    std::fwrite(&len, 4, 1, f);
    std::fwrite(header.data(), 1, header.size(), f);
  }
  std::lock_guard lock(mutex_);
  close_locked();
  file_ = f;
  format_ = format;
  path_ = path.string();
  has_last_ = false;
  written_ = 0;
}

void SampleRecorder::end() {
  std::lock_guard lock(mutex_);
  close_locked();
}

void SampleRecorder::close_locked() noexcept {
  if (file_ == nullptr) return;
  if (std::fclose(file_) != 0 && !write_failed_) {
    write_failed_ = true;
    error_ = "record: writing " + path_ + " failed: " + std::strerror(errno);
    std::fprintf(stderr, "aero2d: error: %s\n", error_.c_str());
  }
  file_ = nullptr;
}

void SampleRecorder::write_locked(const rt::TickRecord& r) noexcept {
  if (file_ == nullptr) return;
  if (has_last_ && r.seq != last_seq_ + 1) {
    const std::uint64_t gap = r.seq - last_seq_ - 1;
    lost_ += gap;
    std::fprintf(stderr, "aero2d: error: recording %s lost %llu samples before loop seq %llu (queue full)\n",
                 path_.c_str(), static_cast<unsigned long long>(gap), static_cast<unsigned long long>(r.seq));
  }
  has_last_ = true;
  last_seq_ = r.seq;
  int rc = 0;
  if (format_ == RecordFormat::csv) {
    const rt::Sample& s = r.sample;
    const char* controller =
        s.controller_slot < controller_names_.size() ? controller_names_[s.controller_slot].c_str() : "?";
    rc = std::fprintf(
        file_, "%llu,%llu,%.3f,%.4f,%.4f,%.5f,%.4f,%.4f,%s,%s,%s,%s,%d,%.2f,%.2f,%.2f,%.2f,%llu,%d\n",
        static_cast<unsigned long long>(r.seq), static_cast<unsigned long long>(s.tick), s.time_s,
        s.reference_rad * kRadToDeg, s.pitch_rad * kRadToDeg, s.truth_pitch_rad * kRadToDeg, s.voltage,
        s.controller_voltage, controller, rt::to_string(s.state), hal::to_string(s.fault),
        ctl::to_string(s.update_status), s.controller_ran ? 1 : 0, static_cast<double>(r.wakeup_latency_us),
        static_cast<double>(s.read_us), static_cast<double>(s.control_us), static_cast<double>(s.write_us),
        static_cast<unsigned long long>(r.overruns), r.final ? 1 : 0);
  } else {
    const BinaryRecord b = to_binary(r);
    rc = std::fwrite(&b, sizeof b, 1, file_) == 1 ? 1 : -1;
  }
  if (rc < 0) {
    write_failed_ = true;
    error_ = "record: writing " + path_ + " failed: " + std::strerror(errno);
    std::fprintf(stderr, "aero2d: error: %s; recording stopped\n", error_.c_str());
    std::fclose(file_);
    file_ = nullptr;
    return;
  }
  ++written_;
}

void SampleRecorder::run() noexcept {
  rt::TickRecord r;
  timespec last_flush{};
  clock_gettime(CLOCK_MONOTONIC, &last_flush);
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
      if (file_ != nullptr && now.tv_sec - last_flush.tv_sec >= 1) {
        std::fflush(file_);  // a crash loses at most about a second
        last_flush = now;
      }
    }
    if (!any) {
      if (stopping_.load(std::memory_order_acquire)) {
        std::lock_guard lock(mutex_);
        while (queue_.try_pop(r)) write_locked(r);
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
  s.active = file_ != nullptr;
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
