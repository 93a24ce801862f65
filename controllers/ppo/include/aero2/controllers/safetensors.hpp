// safetensors: the frozen-policy file format (REFERENCE §6), read and written without running any code.
//
//   [u64 little-endian N][N bytes of JSON header, may be space-padded][raw little-endian row-major buffer]
//   header: {"name": {"dtype": "F32", "shape": [64, 3], "data_offsets": [begin, end]}, ...,
//            "__metadata__": {"key": "value", ...}}
//
// The reader treats every file as hostile: sizes are bounded before anything is allocated, the header's
// nesting depth is checked before JSON parsing (nlohmann recurses), duplicate names are refused, every
// tensor's byte range must match its dtype and shape exactly, and the ranges must tile the buffer from 0 with
// no gaps, overlaps or trailing bytes. Every problem is a SafetensorsError whose message says what is wrong;
// no input can crash the reader or make it read out of bounds.
//
// Not real-time safe (allocates, reads files): used while configuring and by the trainer.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace aero2::ctl {

class SafetensorsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class Dtype : std::uint8_t { boolean, u8, i8, u16, i16, f16, bf16, u32, i32, f32, u64, i64, f64 };

std::size_t dtype_size(Dtype dtype) noexcept;
std::string_view dtype_name(Dtype dtype) noexcept;  // "F32", ...

struct TensorInfo {
  std::string name;
  Dtype dtype = Dtype::f32;
  std::vector<std::uint64_t> shape;
  std::uint64_t begin = 0;  // byte offsets into the buffer
  std::uint64_t end = 0;
  std::uint64_t elements = 0;
};

struct SafetensorsLimits {
  std::uint64_t max_file_bytes = 256ULL << 20;   // a policy is kilobytes; refuse anything absurd up front
  std::uint64_t max_header_bytes = 100'000'000;  // the reference implementation's bound
  std::size_t max_tensors = 4096;
  std::size_t max_rank = 8;
  int max_json_depth = 32;
};

class SafetensorsFile {
 public:
  // Parses a complete file image (copies the buffer).
  static SafetensorsFile parse(std::span<const std::uint8_t> bytes, const SafetensorsLimits& limits = {});
  // Reads and parses a file; the message names the file.
  static SafetensorsFile load(const std::filesystem::path& path, const SafetensorsLimits& limits = {});

  const std::vector<TensorInfo>& tensors() const { return tensors_; }  // in buffer order
  const TensorInfo* find(std::string_view name) const;
  const std::map<std::string, std::string>& metadata() const { return metadata_; }

  // The tensor's values converted to double; F32 and F64 only (throws SafetensorsError otherwise).
  std::vector<double> values(const TensorInfo& tensor) const;

 private:
  std::vector<TensorInfo> tensors_;
  std::map<std::string, std::string> metadata_;
  std::vector<std::uint8_t> buffer_;
};

// A float32 tensor to write.
struct TensorToWrite {
  std::string name;
  std::vector<std::uint64_t> shape;
  std::vector<float> values;  // row-major, size = product(shape)
};

// Encodes tensors (in the given order) and metadata; the header is space-padded to a multiple of 8 bytes so
// the buffer is aligned. Throws SafetensorsError on a shape/size mismatch or a duplicate name.
std::vector<std::uint8_t> encode_safetensors(const std::vector<TensorToWrite>& tensors,
                                             const std::map<std::string, std::string>& metadata);
// Writes atomically (temporary file, then rename); throws SafetensorsError naming the path on failure.
void write_safetensors(const std::filesystem::path& path, const std::vector<TensorToWrite>& tensors,
                       const std::map<std::string, std::string>& metadata);

}  // namespace aero2::ctl
