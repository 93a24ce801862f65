// PpoTrainer checkpoints: a safetensors file (docs/ppo.md, "Checkpoints").
//
//   tensors (little-endian, row-major)         __metadata__ (strings)
//   params, adam_m, adam_v      F32 [P]        format          "aero2-train-checkpoint"
//   last_obs                    F32 [E, O]     format_version  "1"
//   last_dones                  F32 [E]  0/1   fingerprint     configuration + seed (PpoTrainer::fingerprint)
//   episode_reward, _abs_error  F64 [E]        steps, adam_step, episodes, wall_s   decimal
//   recent                      F64 [K, 2]     rng.shuffle, rng.actions, env.rng    64-bit words, decimal
//   env_real                    F64 [E, 23]    env.episode, env.step, env.reads, env.plant_seed
//   history                     F64 [H, 17]    history.columns  the IterationStats fields, in column order
//
// 64-bit integers (random-stream states, seeds, counters) are written as decimal text in the metadata: a
// float64 tensor holds integers exactly only up to 2^53. Every other value keeps its type, so a resumed run
// continues bit-for-bit (tests/test_ppo_training.cpp). The file is read by the project's hardened safetensors
// reader (controllers/src/safetensors.cpp); its writer takes float32 only (policy export), so the float64
// tensors are encoded here in the same layout.
//
// Not real-time code: allocates and does file I/O.
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <type_traits>

#include "aero2/controllers/safetensors.hpp"
#include "aero2/train/ppo_trainer.hpp"

namespace aero2::train {

namespace {

static_assert(std::endian::native == std::endian::little, "checkpoints are written in host byte order");

constexpr const char* kFormat = "aero2-train-checkpoint";
constexpr int kFormatVersion = 1;
constexpr std::size_t kEnvReals = 7 + std::tuple_size_v<decltype(EnvState::targets)>;
// Every IterationStats field, in the order of the `history` tensor's columns: one list for writing, reading
// and the column names.
template <class Stats, class F>
void history_columns(Stats& s, F&& f) {
  f("steps", s.steps);
  f("wall_s", s.wall_s);
  f("rollout_s", s.rollout_s);
  f("update_s", s.update_s);
  f("chunks", s.chunks);
  f("parallel_chunks", s.parallel_chunks);
  f("mean_episode_reward", s.mean_episode_reward);
  f("mean_episode_abs_error_deg", s.mean_episode_abs_error_deg);
  f("episodes", s.episodes);
  f("policy_loss", s.policy_loss);
  f("value_loss", s.value_loss);
  f("entropy_loss", s.entropy_loss);
  f("approx_kl", s.approx_kl);
  f("clip_fraction", s.clip_fraction);
  f("explained_variance", s.explained_variance);
  f("action_std", s.action_std);
  f("eval_abs_error_deg", s.eval_abs_error_deg);
}

std::string history_column_names() {
  std::string names;
  IterationStats s;
  history_columns(s, [&](const char* name, const auto&) {
    if (!names.empty()) names += ' ';
    names += name;
  });
  return names;
}

std::size_t history_width() {
  std::size_t n = 0;
  IterationStats s;
  history_columns(s, [&](const char*, const auto&) { ++n; });
  return n;
}

struct Tensor {
  std::string name;
  const char* dtype;  // "F32" or "F64"
  std::vector<std::uint64_t> shape;
  std::vector<std::uint8_t> bytes;
};

template <class T>
Tensor tensor(std::string name, std::vector<std::uint64_t> shape, const T* data, std::size_t n) {
  static_assert(std::is_same_v<T, float> || std::is_same_v<T, double>);
  Tensor t{std::move(name), std::is_same_v<T, float> ? "F32" : "F64", std::move(shape), {}};
  t.bytes.resize(n * sizeof(T));
  if (n != 0) std::memcpy(t.bytes.data(), data, t.bytes.size());
  return t;
}

// The safetensors layout: u64 header length, JSON header space-padded to 8 bytes, then the tensors.
std::vector<std::uint8_t> encode(const std::vector<Tensor>& tensors,
                                 const std::map<std::string, std::string>& metadata) {
  nlohmann::ordered_json header;
  std::uint64_t offset = 0;
  for (const auto& t : tensors) {
    header[t.name] = {
        {"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", {offset, offset + t.bytes.size()}}};
    offset += t.bytes.size();
  }
  header["__metadata__"] = metadata;
  std::string text = header.dump();
  text.resize((text.size() + 7) / 8 * 8, ' ');
  std::uint64_t total = 8 + text.size();
  for (const auto& t : tensors) total += t.bytes.size();
  std::vector<std::uint8_t> out;
  out.reserve(total);
  const std::uint64_t n = text.size();
  for (int b = 0; b < 8; ++b) out.push_back(static_cast<std::uint8_t>(n >> (8 * b)));  // little-endian
  for (char ch : text) out.push_back(static_cast<std::uint8_t>(ch));
  for (const auto& t : tensors) out.insert(out.end(), t.bytes.begin(), t.bytes.end());
  return out;
}

std::string number(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest text that reads back exactly
  return std::string(buf, r.ptr);
}

std::string words(const std::vector<std::uint64_t>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i != 0) s += ' ';
    s += std::to_string(v[i]);
  }
  return s;
}

// A refused checkpoint: the message names the file and says what is wrong.
[[noreturn]] void refuse(const std::filesystem::path& path, const std::string& why) {
  throw std::runtime_error(path.string() + ": " + why);
}

class Contents {
 public:
  Contents(const std::filesystem::path& path, ctl::SafetensorsFile file)
      : path_(path), file_(std::move(file)) {}

  const std::map<std::string, std::string>& metadata() const { return file_.metadata(); }
  const std::string& meta(const std::string& key) const {
    auto it = file_.metadata().find(key);
    if (it == file_.metadata().end()) refuse(path_, "checkpoint lacks metadata '" + key + "'");
    return it->second;
  }
  std::vector<std::uint64_t> meta_words(const std::string& key, std::size_t expected) const {
    std::vector<std::uint64_t> v;
    const std::string& s = meta(key);
    const char* p = s.data();
    const char* end = s.data() + s.size();
    while (p < end) {
      std::uint64_t w = 0;
      const auto r = std::from_chars(p, end, w);
      if (r.ec != std::errc{})
        refuse(path_, "checkpoint metadata '" + key + "' is not a list of whole numbers");
      v.push_back(w);
      p = r.ptr;
      while (p < end && *p == ' ') ++p;
    }
    if (v.size() != expected)
      refuse(path_, "checkpoint metadata '" + key + "' has " + std::to_string(v.size()) +
                        " values, this "
                        "configuration needs " +
                        std::to_string(expected));
    return v;
  }
  std::uint64_t meta_word(const std::string& key) const { return meta_words(key, 1)[0]; }
  double meta_real(const std::string& key) const {
    const std::string& s = meta(key);
    double v = 0.0;
    const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (r.ec != std::errc{} || r.ptr != s.data() + s.size())
      refuse(path_, "checkpoint metadata '" + key + "' is not a number");
    return v;
  }

  // The tensor's values; its dtype and shape must be what this configuration needs (rows = 0: any number).
  std::vector<double> values(const std::string& name, ctl::Dtype dtype,
                             std::vector<std::uint64_t> shape) const {
    const ctl::TensorInfo* t = file_.find(name);
    if (t == nullptr) refuse(path_, "checkpoint lacks tensor '" + name + "'");
    if (t->dtype != dtype)
      refuse(path_, "tensor '" + name + "' is " + std::string(ctl::dtype_name(t->dtype)) + ", expected " +
                        std::string(ctl::dtype_name(dtype)));
    if (!shape.empty() && shape[0] == 0 && t->shape.size() == shape.size()) shape[0] = t->shape[0];
    if (t->shape != shape)
      refuse(path_, "tensor '" + name + "' has shape " + shape_text(t->shape) +
                        ", this configuration needs " + shape_text(shape) +
                        " (a checkpoint of another configuration?)");
    return file_.values(*t);
  }
  // A count stored in a float64 column: finite, whole, 0 ≤ v ≤ 2^53 (a hostile file cannot make the cast UB).
  std::uint64_t count(double v, const char* what) const {
    if (!(v >= 0.0 && v <= 9007199254740992.0) || v != std::floor(v))
      refuse(path_, std::string("checkpoint history: ") + what + " is not a whole number");
    return static_cast<std::uint64_t>(v);
  }
  template <class Dst>
  void floats(const std::string& name, std::vector<std::uint64_t> shape, Dst& dst) const {
    const auto v = values(name, ctl::Dtype::f32, std::move(shape));
    dst.assign(v.size(), 0.0F);
    for (std::size_t i = 0; i < v.size(); ++i) dst[i] = static_cast<float>(v[i]);  // exact: written as F32
  }

 private:
  static std::string shape_text(const std::vector<std::uint64_t>& s) {
    std::string t = "[";
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (i != 0) t += ", ";
      t += std::to_string(s[i]);
    }
    return t + "]";
  }
  std::filesystem::path path_;
  ctl::SafetensorsFile file_;
};

double exact_count(std::uint64_t v, const char* what) {  // for the float64 history columns
  if (v > (1ULL << 53)) throw std::runtime_error(std::string("checkpoint: ") + what + " beyond 2^53");
  return static_cast<double>(v);
}

}  // namespace

void PpoTrainer::save_checkpoint(const std::filesystem::path& path) const {
  const std::uint64_t n_envs = envs_.size();
  std::vector<double> recent;
  for (const auto& r : recent_) recent.insert(recent.end(), r.begin(), r.end());
  std::vector<float> dones(last_dones_.begin(), last_dones_.end());
  std::vector<double> env_real;
  std::vector<std::uint64_t> env_rng, env_episode, env_step, env_reads, env_seed, action_rng;
  for (const auto& e : envs_) {
    const EnvState s = e.state();
    env_real.insert(env_real.end(), {s.pitch_rad, s.rate_rad_s, s.previous_pitch, s.integral, s.last_action,
                                     s.step_direction, s.imbalance});
    env_real.insert(env_real.end(), s.targets.begin(), s.targets.end());
    env_rng.insert(env_rng.end(), s.rng.begin(), s.rng.end());
    env_episode.push_back(s.episode);
    env_step.push_back(s.step);
    env_reads.push_back(s.reads);
    env_seed.push_back(s.plant_seed);
  }
  for (const auto& r : action_rngs_) action_rng.insert(action_rng.end(), r.state().begin(), r.state().end());
  std::vector<double> history;
  for (const auto& h : history_) {
    history_columns(h, [&](const char* name, const auto& v) {
      if constexpr (std::is_integral_v<std::decay_t<decltype(v)>>) {
        history.push_back(exact_count(v, name));
      } else {
        history.push_back(v);
      }
    });
  }
  const std::uint64_t p = params_.size();
  const std::vector<Tensor> tensors{
      tensor("params", {p}, params_.data(), params_.size()),
      tensor("adam_m", {p}, adam_m_.data(), adam_m_.size()),
      tensor("adam_v", {p}, adam_v_.data(), adam_v_.size()),
      tensor("last_obs", {n_envs, obs_dim_}, last_obs_.data(), last_obs_.size()),
      tensor("last_dones", {n_envs}, dones.data(), dones.size()),
      tensor("episode_reward", {n_envs}, episode_reward_.data(), episode_reward_.size()),
      tensor("episode_abs_error", {n_envs}, episode_abs_error_.data(), episode_abs_error_.size()),
      tensor("recent", {recent_.size(), 2}, recent.data(), recent.size()),
      tensor("env_real", {n_envs, kEnvReals}, env_real.data(), env_real.size()),
      tensor("history", {history_.size(), history_width()}, history.data(), history.size()),
  };
  const std::map<std::string, std::string> metadata{
      {"format", kFormat},
      {"format_version", std::to_string(kFormatVersion)},
      {"fingerprint", fingerprint()},
      {"steps", std::to_string(steps_)},
      {"adam_step", std::to_string(adam_step_)},
      {"episodes", std::to_string(episodes_)},
      {"wall_s", number(wall_s_)},
      {"rng.shuffle", words({shuffle_rng_.state().begin(), shuffle_rng_.state().end()})},
      {"rng.actions", words(action_rng)},
      {"env.rng", words(env_rng)},
      {"env.episode", words(env_episode)},
      {"env.step", words(env_step)},
      {"env.reads", words(env_reads)},
      {"env.plant_seed", words(env_seed)},
      {"history.columns", history_column_names()},
  };
  const std::vector<std::uint8_t> bytes = encode(tensors, metadata);
  const auto tmp = std::filesystem::path(path.string() + ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(path.string() + ": cannot write checkpoint");
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) throw std::runtime_error(path.string() + ": checkpoint write failed");
  }
  std::filesystem::rename(tmp, path);
}

void PpoTrainer::load_checkpoint(const std::filesystem::path& path) {
  {
    // The format before version 1 dumped structs; say so rather than "not safetensors".
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error(path.string() + ": cannot open checkpoint");
    char magic[8] = {};
    in.read(magic, sizeof magic);
    if (in.gcount() == 8 && std::memcmp(magic, "A2PPOCK1", 8) == 0)
      refuse(path,
             "checkpoint in the pre-safetensors format of an older aero2-train; it cannot be resumed by "
             "this version (start again, or resume with the aero2-train that wrote it)");
  }
  std::optional<Contents> file;
  try {
    file.emplace(path, ctl::SafetensorsFile::load(path));
  } catch (const ctl::SafetensorsError& e) {
    throw std::runtime_error(std::string("not an aero2-train checkpoint: ") + e.what());
  }
  const Contents& c = *file;
  const auto format = c.metadata().find("format");
  if (format == c.metadata().end() || format->second != kFormat)
    refuse(path, "not an aero2-train checkpoint (a safetensors file without __metadata__ format = \"" +
                     std::string(kFormat) + "\"; a policy file?)");
  if (c.meta("format_version") != std::to_string(kFormatVersion))
    refuse(path, "checkpoint format version " + c.meta("format_version") +
                     "; this aero2-train reads version " + std::to_string(kFormatVersion));
  if (c.meta("fingerprint") != fingerprint())
    refuse(path, "checkpoint was made with a different configuration or seed");

  const std::uint64_t n_envs = envs_.size();
  const std::uint64_t p = params_.size();
  // Everything is read and checked before any member changes: a refused file leaves the trainer as it was.
  AlignedVector<float> params, adam_m, adam_v, last_obs;
  std::vector<float> dones;
  c.floats("params", {p}, params);
  c.floats("adam_m", {p}, adam_m);
  c.floats("adam_v", {p}, adam_v);
  c.floats("last_obs", {n_envs, obs_dim_}, last_obs);
  c.floats("last_dones", {n_envs}, dones);
  const auto episode_reward = c.values("episode_reward", ctl::Dtype::f64, {n_envs});
  const auto episode_abs_error = c.values("episode_abs_error", ctl::Dtype::f64, {n_envs});
  const auto recent = c.values("recent", ctl::Dtype::f64, {0, 2});
  if (recent.size() > 200) refuse(path, "tensor 'recent' holds more than the last 100 episodes");
  const auto env_real = c.values("env_real", ctl::Dtype::f64, {n_envs, kEnvReals});
  const std::size_t width = history_width();
  const auto history = c.values("history", ctl::Dtype::f64, {0, width});
  if (c.meta("history.columns") != history_column_names())
    refuse(path, "checkpoint history has other columns");
  const auto shuffle = c.meta_words("rng.shuffle", 4);
  const auto action_rng = c.meta_words("rng.actions", 4 * n_envs);
  const auto env_rng = c.meta_words("env.rng", 4 * n_envs);
  const auto env_episode = c.meta_words("env.episode", n_envs);
  const auto env_step = c.meta_words("env.step", n_envs);
  const auto env_reads = c.meta_words("env.reads", n_envs);
  const auto env_seed = c.meta_words("env.plant_seed", n_envs);
  const std::uint64_t steps = c.meta_word("steps"), adam_step = c.meta_word("adam_step");
  const std::uint64_t episodes = c.meta_word("episodes");
  const double wall_s = c.meta_real("wall_s");

  std::vector<IterationStats> parsed_history;
  for (std::size_t i = 0; i < history.size(); i += width) {
    const double* h = history.data() + i;
    IterationStats s;
    std::size_t k = 0;
    history_columns(s, [&](const char* name, auto& v) {
      using T = std::decay_t<decltype(v)>;
      if constexpr (std::is_integral_v<T>) {
        v = static_cast<T>(c.count(h[k++], name));
      } else {
        v = h[k++];
      }
    });
    parsed_history.push_back(s);
  }

  steps_ = steps;
  history_ = std::move(parsed_history);
  adam_step_ = adam_step;
  episodes_ = static_cast<std::size_t>(episodes);
  wall_s_ = wall_s;
  params_ = std::move(params);
  adam_m_ = std::move(adam_m);
  adam_v_ = std::move(adam_v);
  last_obs_ = std::move(last_obs);
  for (std::size_t e = 0; e < n_envs; ++e) last_dones_[e] = dones[e] != 0.0F ? 1 : 0;
  episode_reward_ = episode_reward;
  episode_abs_error_ = episode_abs_error;
  recent_.clear();
  for (std::size_t i = 0; i + 1 < recent.size(); i += 2) recent_.push_back({recent[i], recent[i + 1]});
  shuffle_rng_.set_state({shuffle[0], shuffle[1], shuffle[2], shuffle[3]});
  for (std::size_t e = 0; e < n_envs; ++e) {
    action_rngs_[e].set_state(
        {action_rng[4 * e], action_rng[4 * e + 1], action_rng[4 * e + 2], action_rng[4 * e + 3]});
    EnvState s;
    s.rng = {env_rng[4 * e], env_rng[4 * e + 1], env_rng[4 * e + 2], env_rng[4 * e + 3]};
    s.episode = env_episode[e];
    s.step = env_step[e];
    s.reads = env_reads[e];
    s.plant_seed = env_seed[e];
    const double* r = env_real.data() + e * kEnvReals;
    s.pitch_rad = r[0];
    s.rate_rad_s = r[1];
    s.previous_pitch = r[2];
    s.integral = r[3];
    s.last_action = r[4];
    s.step_direction = r[5];
    s.imbalance = r[6];
    std::copy(r + 7, r + kEnvReals, s.targets.begin());
    envs_[e].restore(s);
  }
}

}  // namespace aero2::train
