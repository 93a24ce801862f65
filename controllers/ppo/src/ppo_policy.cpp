#include "aero2/controllers/ppo_policy.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <set>

namespace aero2::ctl {

namespace {

[[noreturn]] void fail(const std::string& message) {
  throw PolicyError(message);
}

double metadata_number(const std::map<std::string, std::string>& e, const std::string& key) {
  const auto it = e.find(key);
  if (it == e.end()) fail("metadata: missing required entry \"" + key + "\"");
  const std::string& s = it->second;
  double v = 0.0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || ptr != s.data() + s.size() || s.empty() || !std::isfinite(v)) {
    fail("metadata: \"" + key + "\" = \"" + s + "\" is not a finite number");
  }
  return v;
}

std::string shape_text(const std::vector<std::uint64_t>& shape) {
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

// Reads one tensor of an expected shape as doubles, refusing other dtypes and non-finite values.
std::vector<double> tensor(const SafetensorsFile& f, const std::string& name,
                           const std::vector<std::uint64_t>& shape, std::set<std::string>& used) {
  const TensorInfo* t = f.find(name);
  if (t == nullptr) fail("missing tensor \"" + name + "\"");
  used.insert(name);
  if (t->dtype != Dtype::f32 && t->dtype != Dtype::f64) {
    fail("tensor \"" + name + "\" has dtype " + std::string(dtype_name(t->dtype)) + "; expected F32 or F64");
  }
  if (t->shape != shape)
    fail("tensor \"" + name + "\" has shape " + shape_text(t->shape) + "; expected " + shape_text(shape));
  auto v = f.values(*t);
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i]))
      fail("tensor \"" + name + "\" holds a non-finite value at element " + std::to_string(i));
  }
  return v;
}

// An MLP (hidden layers, then a 1-output head) under `prefix`.{0,2,4..} and `head`.
std::vector<DenseLayer> read_mlp(const SafetensorsFile& f, const std::string& prefix, const std::string& head,
                                 std::size_t in, std::set<std::string>& used, DenseLayer& head_out) {
  std::vector<DenseLayer> layers;
  for (std::size_t k = 0;; ++k) {
    const std::string w = prefix + "." + std::to_string(2 * k) + ".weight";
    const TensorInfo* t = f.find(w);
    if (t == nullptr) break;
    if (layers.size() == kMaxHiddenLayers)
      fail(prefix + ": more than " + std::to_string(kMaxHiddenLayers) + " hidden layers");
    if (t->shape.size() != 2) fail("tensor \"" + w + "\" must be 2-D [out, in]");
    const auto out = t->shape[0];
    if (out == 0 || out > kMaxLayerWidth)
      fail("tensor \"" + w + "\": width " + std::to_string(out) + " outside 1.." +
           std::to_string(kMaxLayerWidth));
    DenseLayer l;
    l.in = in;
    l.out = static_cast<std::size_t>(out);
    l.weight = tensor(f, w, {out, in}, used);
    l.bias = tensor(f, prefix + "." + std::to_string(2 * k) + ".bias", {out}, used);
    in = l.out;
    layers.push_back(std::move(l));
  }
  head_out.in = in;
  head_out.out = 1;
  head_out.weight = tensor(f, head + ".weight", {1, in}, used);
  head_out.bias = tensor(f, head + ".bias", {1}, used);
  return layers;
}

}  // namespace

const char* to_string(Activation a) noexcept {
  return a == Activation::relu ? "relu" : "tanh";
}

PolicyMetadata parse_policy_metadata(const std::map<std::string, std::string>& entries) {
  PolicyMetadata m;
  m.entries = entries;
  const auto format = entries.find("format");
  if (format == entries.end())
    fail("metadata: missing \"format\" (expected \"" + std::string(kPolicyFormat) + "\")");
  if (format->second != kPolicyFormat) {
    fail("metadata: format \"" + format->second + "\" is not \"" + std::string(kPolicyFormat) + "\"");
  }
  const auto obs = entries.find("observation");
  if (obs == entries.end())
    fail("metadata: missing \"observation\" (e.g. \"delta_rad,pitch_step_rad,pitch_rad\")");
  try {
    m.observation = parse_terms(obs->second);
  } catch (const std::invalid_argument& e) {
    fail(std::string("metadata: observation: ") + e.what());
  }
  if (m.observation.size() > PpoObservation::kMaxTerms) fail("metadata: observation has too many terms");
  m.period_s = metadata_number(entries, "period_s");
  if (!(m.period_s >= 1e-4 && m.period_s <= 10.0)) fail("metadata: period_s must be in [1e-4, 10] s");
  m.action_low = metadata_number(entries, "action_low");
  m.action_high = metadata_number(entries, "action_high");
  if (!(m.action_low < m.action_high)) fail("metadata: action_low must be < action_high");
  m.action_scale_v = metadata_number(entries, "action_scale_v");
  if (!(m.action_scale_v > 0.0 && m.action_scale_v <= 1000.0))
    fail("metadata: action_scale_v must be in (0, 1000] V");
  const bool integral = std::find(m.observation.begin(), m.observation.end(),
                                  ObservationTerm::integral_rad_s) != m.observation.end();
  if (integral) {
    m.integral_limit_rad_s = metadata_number(entries, "integral_limit_rad_s");
    if (!(m.integral_limit_rad_s > 0.0)) fail("metadata: integral_limit_rad_s must be > 0");
  }
  const auto act = entries.find("activation");
  if (act == entries.end()) {
    fail(
        "metadata: missing \"activation\" (\"tanh\" or \"relu\", SB3's policy_kwargs.activation_fn; it is "
        "not "
        "in the state dict, so it is not assumed)");
  }
  if (act->second == "tanh") {
    m.activation = Activation::tanh;
  } else if (act->second == "relu") {
    m.activation = Activation::relu;
  } else {
    fail("metadata: activation \"" + act->second + "\" is not supported (tanh or relu)");
  }
  return m;
}

std::map<std::string, std::string> policy_metadata_entries(const PolicyMetadata& m,
                                                           const std::map<std::string, std::string>& extra) {
  auto num = [](double v) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return std::string(buf);
  };
  std::map<std::string, std::string> e = extra;
  e["format"] = kPolicyFormat;
  e["observation"] = join_terms(m.observation);
  e["period_s"] = num(m.period_s);
  e["action_low"] = num(m.action_low);
  e["action_high"] = num(m.action_high);
  e["action_scale_v"] = num(m.action_scale_v);
  e["activation"] = to_string(m.activation);
  if (m.integral_limit_rad_s > 0.0) e["integral_limit_rad_s"] = num(m.integral_limit_rad_s);
  return e;
}

PpoPolicy PpoPolicy::load(const std::filesystem::path& path) {
  const SafetensorsFile file = SafetensorsFile::load(path);
  try {
    return from_safetensors(file);
  } catch (const PolicyError& e) {
    throw PolicyError(path.string() + ": " + e.what());
  } catch (const SafetensorsError& e) {
    throw PolicyError(path.string() + ": " + e.what());
  }
}

PpoPolicy PpoPolicy::from_safetensors(const SafetensorsFile& file) {
  PpoPolicy p;
  p.metadata_ = parse_policy_metadata(file.metadata());
  std::set<std::string> used;
  const std::size_t obs = p.metadata_.observation.size();
  p.hidden_ = read_mlp(file, "mlp_extractor.policy_net", "action_net", obs, used, p.head_);
  p.log_std_ = tensor(file, "log_std", {1}, used)[0];
  const bool critic = file.find("value_net.weight") != nullptr || file.find("value_net.bias") != nullptr ||
                      file.find("mlp_extractor.value_net.0.weight") != nullptr;
  if (critic) {
    DenseLayer value_head;
    (void)read_mlp(file, "mlp_extractor.value_net", "value_net", obs, used, value_head);
    p.has_critic_ = true;
  }
  for (const auto& t : file.tensors()) {
    if (used.count(t.name) == 0)
      fail("unexpected tensor \"" + t.name + "\" (not part of an SB3 MlpPolicy with this layout)");
  }
  p.max_width_ = std::max<std::size_t>(1, obs);
  for (const auto& l : p.hidden_) p.max_width_ = std::max(p.max_width_, l.out);
  return p;
}

double PpoPolicy::mean_action(std::span<const double> obs, std::span<double> ws) const noexcept {
  if (obs.size() < observation_size() || ws.size() < workspace_size()) return std::nan("");
  const double* x = obs.data();
  double* a = ws.data();
  double* b = ws.data() + max_width_;
  const bool relu = metadata_.activation == Activation::relu;
  for (const auto& l : hidden_) {
    for (std::size_t j = 0; j < l.out; ++j) {
      const double* w = l.weight.data() + j * l.in;
      double s = l.bias[j];
      for (std::size_t i = 0; i < l.in; ++i) s += w[i] * x[i];
      a[j] = relu ? std::max(0.0, s) : std::tanh(s);
    }
    x = a;
    std::swap(a, b);
  }
  double s = head_.bias[0];
  for (std::size_t i = 0; i < head_.in; ++i) s += head_.weight[i] * x[i];
  return s;
}

double PpoPolicy::voltage(std::span<const double> obs, std::span<double> ws) const noexcept {
  const double mean = mean_action(obs, ws);
  if (!std::isfinite(mean)) return mean;
  return metadata_.action_scale_v * std::clamp(mean, metadata_.action_low, metadata_.action_high);
}

}  // namespace aero2::ctl
