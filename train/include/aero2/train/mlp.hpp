// A multilayer perceptron (tanh hidden layers, linear output) evaluated on whole minibatches with Eigen, for
// the PPO trainer. Parameters live in one contiguous buffer (per layer: weight [out, in] row-major, as
// safetensors and PyTorch store it, then bias [out]), so Adam, gradient clipping, checkpoints and export work
// on flat arrays and the actor's and critic's gradients can be computed on different threads.
//
// Activations are column-major [features × batch]: one column per sample. Templated on the scalar so the
// trainer runs in float (Eigen vectorises float tanh) and the gradient tests run in double.
// forward()/backward() allocate only when the batch size changes (scratch matrices in the Cache).
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <cstddef>
#include <new>
#include <stdexcept>
#include <vector>

#include "aero2/train/rng.hpp"

namespace aero2::train {

// Eigen picks its vectorised code path, and so the order in which a dot product is summed, by the alignment
// of the data it is given. So that results never depend on where the heap happened to put a buffer, every
// buffer the networks read is 64-byte aligned and every layer starts on a 16-float boundary.
inline constexpr std::size_t kAlignBytes = 64;
inline constexpr std::size_t kAlignFloats = 16;
inline constexpr std::size_t align_up(std::size_t n) {
  return (n + kAlignFloats - 1) / kAlignFloats * kAlignFloats;
}

template <class T>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <class U>
  AlignedAllocator(const AlignedAllocator<U>& /*other*/) {}
  T* allocate(std::size_t n) {
    return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(kAlignBytes)));
  }
  void deallocate(T* p, std::size_t /*n*/) { ::operator delete(p, std::align_val_t(kAlignBytes)); }
  template <class U>
  bool operator==(const AlignedAllocator<U>& /*other*/) const {
    return true;
  }
};
template <class T>
using AlignedVector = std::vector<T, AlignedAllocator<T>>;

struct LayerShape {
  std::size_t in = 0;
  std::size_t out = 0;
  std::size_t weight_offset = 0;  // into the parameter buffer
  std::size_t bias_offset = 0;
};

template <class S>
class Mlp {
 public:
  using Matrix = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>;
  using RowMajorMatrix = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using Vector = Eigen::Matrix<S, Eigen::Dynamic, 1>;

  struct Cache {
    std::vector<Matrix> input;  // input[k]: the input of layer k (input[0] = x)
    Matrix out;                 // [out × batch]
    Matrix dz, da;              // backward scratch
  };

  Mlp() = default;
  Mlp(std::size_t in, const std::vector<std::size_t>& hidden, std::size_t out) {
    if (in == 0 || out == 0) throw std::invalid_argument("mlp: zero-sized input or output");
    std::size_t prev = in;
    std::size_t offset = 0;
    auto add = [&](std::size_t width) {
      if (width == 0) throw std::invalid_argument("mlp: zero-width layer");
      LayerShape l{prev, width, offset, align_up(offset + prev * width)};
      offset = align_up(l.bias_offset + width);
      layers_.push_back(l);
      prev = width;
    };
    for (std::size_t h : hidden) add(h);
    add(out);
    count_ = offset;
  }

  std::size_t parameter_count() const { return count_; }
  std::size_t input_size() const { return layers_.front().in; }
  std::size_t output_size() const { return layers_.back().out; }
  const std::vector<LayerShape>& layers() const { return layers_; }
  std::size_t max_width() const {
    std::size_t w = input_size();
    for (const auto& l : layers_) w = std::max(w, l.out);
    return w;
  }

  static Eigen::Map<const RowMajorMatrix> weight(const S* p, const LayerShape& l) {
    return Eigen::Map<const RowMajorMatrix>(p + l.weight_offset, static_cast<Eigen::Index>(l.out),
                                            static_cast<Eigen::Index>(l.in));
  }
  static Eigen::Map<RowMajorMatrix> weight(S* p, const LayerShape& l) {
    return Eigen::Map<RowMajorMatrix>(p + l.weight_offset, static_cast<Eigen::Index>(l.out),
                                      static_cast<Eigen::Index>(l.in));
  }
  static Eigen::Map<const Vector> bias(const S* p, const LayerShape& l) {
    return Eigen::Map<const Vector>(p + l.bias_offset, static_cast<Eigen::Index>(l.out));
  }
  static Eigen::Map<Vector> bias(S* p, const LayerShape& l) {
    return Eigen::Map<Vector>(p + l.bias_offset, static_cast<Eigen::Index>(l.out));
  }

  // Batched forward pass; the result is cache.out.
  void forward(const S* params, const Eigen::Ref<const Matrix>& x, Cache& cache) const {
    cache.input.resize(layers_.size());
    cache.input[0] = x;
    for (std::size_t k = 0; k < layers_.size(); ++k) {
      const auto& l = layers_[k];
      Matrix& dst = k + 1 < layers_.size() ? cache.input[k + 1] : cache.out;
      dst.resize(static_cast<Eigen::Index>(l.out), x.cols());
      dst.noalias() = weight(params, l) * cache.input[k];
      dst.colwise() += bias(params, l);
      if (k + 1 < layers_.size()) dst = dst.array().tanh();
    }
  }

  // Gradients of Σ d_out ⊙ out with respect to the parameters, written (not added) to grads. Uses the
  // activations of the last forward() on this cache.
  void backward(const S* params, Cache& cache, const Eigen::Ref<const Matrix>& d_out, S* grads) const {
    cache.dz = d_out;
    for (std::size_t k = layers_.size(); k-- > 0;) {
      const auto& l = layers_[k];
      const Matrix& in = cache.input[k];
      weight(grads, l).noalias() = cache.dz * in.transpose();
      bias(grads, l) = cache.dz.rowwise().sum();
      if (k == 0) break;
      cache.da.resize(static_cast<Eigen::Index>(l.in), cache.dz.cols());
      cache.da.noalias() = weight(params, l).transpose() * cache.dz;
      cache.dz = cache.da.array() * (S(1) - in.array().square());
    }
  }

  // Doubles/floats forward_one() needs as workspace.
  std::size_t workspace_size() const { return 3 * align_up(max_width()); }

  // One sample, no allocation: x has input_size() values, workspace workspace_size() values; returns output
  // 0. For results independent of memory placement, params and workspace are 64-byte aligned (AlignedVector);
  // x is copied into the workspace first, so its alignment does not matter.
  S forward_one(const S* params, const S* x, S* workspace) const {
    const std::size_t w = align_up(max_width());
    S* a = workspace;
    S* b = workspace + w;
    S* in = workspace + 2 * w;
    std::copy(x, x + input_size(), in);
    const S* cur = in;
    for (std::size_t k = 0; k < layers_.size(); ++k) {
      const auto& l = layers_[k];
      Eigen::Map<Vector> y(a, static_cast<Eigen::Index>(l.out));
      y.noalias() = weight(params, l) * Eigen::Map<const Vector>(cur, static_cast<Eigen::Index>(l.in));
      y += bias(params, l);
      if (k + 1 < layers_.size()) y = y.array().tanh();
      cur = a;
      std::swap(a, b);
    }
    return cur[0];
  }

 private:
  std::vector<LayerShape> layers_;
  std::size_t count_ = 0;
};

// PyTorch's nn.init.orthogonal_ (as SB3 applies it): a QR of a standard-normal [rows, cols] matrix
// (transposed when rows < cols), columns sign-corrected by diag(R), times gain.
template <class S>
void orthogonal_init(S* weight_row_major, std::size_t rows, std::size_t cols, double gain, Rng& rng) {
  const bool transpose = rows < cols;
  const auto m = static_cast<Eigen::Index>(transpose ? cols : rows);
  const auto n = static_cast<Eigen::Index>(transpose ? rows : cols);
  Eigen::MatrixXd a(m, n);
  // Filled in the row-major order of the [rows, cols] tensor, like torch's normal_ on the flat tensor.
  Eigen::MatrixXd flat(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
  for (Eigen::Index r = 0; r < flat.rows(); ++r) {
    for (Eigen::Index c = 0; c < flat.cols(); ++c) flat(r, c) = rng.normal();
  }
  a = transpose ? Eigen::MatrixXd(flat.transpose()) : flat;
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(m, n);
  const Eigen::MatrixXd r = qr.matrixQR().topRows(n).template triangularView<Eigen::Upper>();
  for (Eigen::Index j = 0; j < n; ++j) {
    if (r(j, j) < 0.0) q.col(j) = -q.col(j);
  }
  const Eigen::MatrixXd w = transpose ? Eigen::MatrixXd(q.transpose()) : q;
  for (std::size_t r2 = 0; r2 < rows; ++r2) {
    for (std::size_t c = 0; c < cols; ++c) {
      weight_row_major[r2 * cols + c] =
          static_cast<S>(gain * w(static_cast<Eigen::Index>(r2), static_cast<Eigen::Index>(c)));
    }
  }
}

// SB3's initialisation of an actor or critic MLP: orthogonal weights (gain √2 for hidden layers, head_gain
// for the output layer), zero biases.
template <class S>
void sb3_init(const Mlp<S>& net, S* params, double head_gain, Rng& rng) {
  const auto& layers = net.layers();
  for (std::size_t k = 0; k < layers.size(); ++k) {
    const auto& l = layers[k];
    const double gain = k + 1 < layers.size() ? std::sqrt(2.0) : head_gain;
    orthogonal_init(params + l.weight_offset, l.out, l.in, gain, rng);
    for (std::size_t j = 0; j < l.out; ++j) params[l.bias_offset + j] = S(0);
  }
}

}  // namespace aero2::train
