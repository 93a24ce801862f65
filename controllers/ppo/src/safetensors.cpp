#include "aero2/controllers/safetensors.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>

#include "aero2/base/json_depth.hpp"

namespace aero2::ctl {

static_assert(std::endian::native == std::endian::little,
              "safetensors buffers are little-endian; a big-endian host needs byte swapping here");

namespace {

using nlohmann::json;

struct DtypeEntry {
  Dtype dtype;
  std::string_view name;
  std::size_t size;
};

constexpr DtypeEntry kDtypes[] = {
    {Dtype::boolean, "BOOL", 1}, {Dtype::u8, "U8", 1},   {Dtype::i8, "I8", 1},     {Dtype::u16, "U16", 2},
    {Dtype::i16, "I16", 2},      {Dtype::f16, "F16", 2}, {Dtype::bf16, "BF16", 2}, {Dtype::u32, "U32", 4},
    {Dtype::i32, "I32", 4},      {Dtype::f32, "F32", 4}, {Dtype::u64, "U64", 8},   {Dtype::i64, "I64", 8},
    {Dtype::f64, "F64", 8},
};

[[noreturn]] void fail(const std::string& message) {
  throw SafetensorsError(message);
}

// Builds the DOM like nlohmann's own parser, and additionally refuses duplicate keys in any object (nlohmann
// would silently keep the last one, so two tensors of the same name could hide one another).
class StrictSax final : public json::json_sax_t {
 public:
  explicit StrictSax(json& result) : dom_(result, false) {}

  bool null() override { return dom_.null(); }
  bool boolean(bool v) override { return dom_.boolean(v); }
  bool number_integer(number_integer_t v) override { return dom_.number_integer(v); }
  bool number_unsigned(number_unsigned_t v) override { return dom_.number_unsigned(v); }
  bool number_float(number_float_t v, const string_t& s) override { return dom_.number_float(v, s); }
  bool string(string_t& v) override { return dom_.string(v); }
  bool binary(binary_t& v) override { return dom_.binary(v); }
  bool start_object(std::size_t n) override {
    keys_.emplace_back();
    return dom_.start_object(n);
  }
  bool key(string_t& k) override {
    if (!keys_.back().insert(k).second) {
      error_ = "duplicate key \"" + k + "\" in the header";
      return false;
    }
    return dom_.key(k);
  }
  bool end_object() override {
    keys_.pop_back();
    return dom_.end_object();
  }
  bool start_array(std::size_t n) override { return dom_.start_array(n); }
  bool end_array() override { return dom_.end_array(); }
  bool parse_error(std::size_t /*position*/, const std::string& /*last_token*/,
                   const nlohmann::detail::exception& ex) override {
    error_ = std::string("header is not valid JSON: ") + ex.what();
    return false;
  }

  const std::string& error() const { return error_; }

 private:
  nlohmann::detail::json_sax_dom_parser<json> dom_;
  std::vector<std::set<std::string>> keys_;
  std::string error_;
};

std::uint64_t read_u64_le(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

bool non_negative_integer(const json& j, std::uint64_t& out) {
  if (j.is_number_unsigned()) {
    out = j.get<std::uint64_t>();
    return true;
  }
  if (j.is_number_integer()) {
    const auto v = j.get<std::int64_t>();
    if (v < 0) return false;
    out = static_cast<std::uint64_t>(v);
    return true;
  }
  return false;
}

bool checked_mul(std::uint64_t a, std::uint64_t b, std::uint64_t& out) {
  if (a != 0 && b > std::numeric_limits<std::uint64_t>::max() / a) return false;
  out = a * b;
  return true;
}

TensorInfo parse_tensor_entry(const std::string& name, const json& entry, const SafetensorsLimits& limits) {
  const std::string where = "tensor \"" + name + "\": ";
  if (name.empty()) fail("a tensor has an empty name");
  if (!entry.is_object()) fail(where + "entry must be an object with dtype, shape and data_offsets");
  for (auto it = entry.begin(); it != entry.end(); ++it) {
    if (it.key() != "dtype" && it.key() != "shape" && it.key() != "data_offsets") {
      fail(where + "unknown field \"" + it.key() + "\"");
    }
  }
  TensorInfo t;
  t.name = name;
  const auto dt = entry.find("dtype");
  if (dt == entry.end() || !dt->is_string()) fail(where + "dtype missing or not a string");
  const auto& dname = dt->get_ref<const std::string&>();
  const auto known = std::find_if(std::begin(kDtypes), std::end(kDtypes),
                                  [&](const DtypeEntry& e) { return e.name == dname; });
  if (known == std::end(kDtypes)) fail(where + "unknown dtype \"" + dname + "\"");
  t.dtype = known->dtype;

  const auto shape = entry.find("shape");
  if (shape == entry.end() || !shape->is_array()) fail(where + "shape missing or not an array");
  if (shape->size() > limits.max_rank)
    fail(where + "rank " + std::to_string(shape->size()) + " exceeds " + std::to_string(limits.max_rank));
  t.elements = 1;
  for (const auto& d : *shape) {
    std::uint64_t dim = 0;
    if (!non_negative_integer(d, dim)) fail(where + "shape entries must be non-negative integers");
    t.shape.push_back(dim);
    if (!checked_mul(t.elements, dim, t.elements)) fail(where + "element count overflows");
  }

  const auto offsets = entry.find("data_offsets");
  if (offsets == entry.end() || !offsets->is_array() || offsets->size() != 2) {
    fail(where + "data_offsets must be [begin, end]");
  }
  if (!non_negative_integer((*offsets)[0], t.begin) || !non_negative_integer((*offsets)[1], t.end)) {
    fail(where + "data_offsets must be non-negative integers");
  }
  if (t.end < t.begin) fail(where + "data_offsets end < begin");
  std::uint64_t bytes = 0;
  if (!checked_mul(t.elements, known->size, bytes)) fail(where + "byte size overflows");
  if (t.end - t.begin != bytes) {
    fail(where + "data_offsets span " + std::to_string(t.end - t.begin) + " bytes but shape and dtype need " +
         std::to_string(bytes));
  }
  return t;
}

}  // namespace

std::size_t dtype_size(Dtype dtype) noexcept {
  for (const auto& e : kDtypes) {
    if (e.dtype == dtype) return e.size;
  }
  return 0;
}

std::string_view dtype_name(Dtype dtype) noexcept {
  for (const auto& e : kDtypes) {
    if (e.dtype == dtype) return e.name;
  }
  return "?";
}

SafetensorsFile SafetensorsFile::parse(std::span<const std::uint8_t> bytes, const SafetensorsLimits& limits) {
  if (bytes.size() > limits.max_file_bytes)
    fail("file of " + std::to_string(bytes.size()) + " bytes exceeds the limit");
  if (bytes.size() < 8)
    fail("file too short for the 8-byte header length (" + std::to_string(bytes.size()) + " bytes)");
  const std::uint64_t n = read_u64_le(bytes.data());
  if (n > limits.max_header_bytes)
    fail("header length " + std::to_string(n) + " exceeds the limit of " +
         std::to_string(limits.max_header_bytes));
  if (n > bytes.size() - 8) {
    fail("header length " + std::to_string(n) + " runs past the end of the file (" +
         std::to_string(bytes.size()) + " bytes): truncated?");
  }
  if (n < 2) fail("header too short to be a JSON object");
  const std::string_view text(reinterpret_cast<const char*>(bytes.data() + 8), static_cast<std::size_t>(n));
  if (text.front() != '{') fail("header must start with '{'");
  // The JSON parser stops at a NUL byte as if the input ended there: whatever follows it (padding, a second
  // object) would be accepted unread. The format pads with spaces only.
  if (const auto nul = text.find('\0'); nul != std::string_view::npos)
    fail("header holds a NUL byte at offset " + std::to_string(nul) + " (padding must be spaces)");
  if (base::json_nesting_depth(text, limits.max_json_depth) > limits.max_json_depth)
    fail("header nesting deeper than " + std::to_string(limits.max_json_depth));

  json header;
  StrictSax sax(header);
  const bool ok = json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, true);
  if (!ok || !sax.error().empty())
    fail(sax.error().empty() ? std::string("header is not valid JSON") : sax.error());
  if (!header.is_object()) fail("header must be a JSON object");
  if (header.size() > limits.max_tensors + 1)
    fail("header lists more than " + std::to_string(limits.max_tensors) + " tensors");

  SafetensorsFile file;
  const std::uint64_t buffer_size = bytes.size() - 8 - n;
  for (auto it = header.begin(); it != header.end(); ++it) {
    if (it.key() == "__metadata__") {
      if (!it->is_object()) fail("__metadata__ must be an object of strings");
      for (auto m = it->begin(); m != it->end(); ++m) {
        if (!m->is_string()) fail("__metadata__ value of \"" + m.key() + "\" is not a string");
        file.metadata_.emplace(m.key(), m->get<std::string>());
      }
      continue;
    }
    file.tensors_.push_back(parse_tensor_entry(it.key(), *it, limits));
  }
  std::sort(file.tensors_.begin(), file.tensors_.end(), [](const TensorInfo& a, const TensorInfo& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  // Each tensor's range is checked on its own first, so that an out-of-range tensor is the one named (sorted
  // by offset it would otherwise show up as a gap after its neighbour).
  for (const auto& t : file.tensors_) {
    if (t.end > buffer_size) {
      fail("tensor \"" + t.name + "\": data_offsets [" + std::to_string(t.begin) + ", " +
           std::to_string(t.end) + "] run past the end of the buffer (" + std::to_string(buffer_size) +
           " bytes): truncated file?");
    }
  }
  std::uint64_t cursor = 0;
  const TensorInfo* previous = nullptr;
  for (const auto& t : file.tensors_) {
    if (t.begin < cursor) {
      fail("tensor \"" + t.name + "\" starts at byte " + std::to_string(t.begin) + ", inside tensor \"" +
           previous->name + "\" (which ends at " + std::to_string(cursor) + "): the tensors overlap");
    }
    if (t.begin > cursor) {
      fail("tensor \"" + t.name + "\" starts at byte " + std::to_string(t.begin) +
           " but the data before it ends at " + std::to_string(cursor) + ": a gap of " +
           std::to_string(t.begin - cursor) + " bytes");
    }
    cursor = t.end;
    previous = &t;
  }
  if (cursor != buffer_size) {
    fail("tensor data ends at byte " + std::to_string(cursor) + " but the buffer holds " +
         std::to_string(buffer_size) + " bytes (truncated file or trailing data)");
  }
  file.buffer_.assign(bytes.begin() + static_cast<std::ptrdiff_t>(8 + n), bytes.end());
  return file;
}

SafetensorsFile SafetensorsFile::load(const std::filesystem::path& path, const SafetensorsLimits& limits) {
  try {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) fail("not a regular file");
    const auto size = std::filesystem::file_size(path, ec);
    if (ec) fail("cannot read its size: " + ec.message());
    if (size > limits.max_file_bytes) fail("file of " + std::to_string(size) + " bytes exceeds the limit");
    std::ifstream in(path, std::ios::binary);
    if (!in) fail("cannot open");
    std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
    in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    if (in.gcount() != static_cast<std::streamsize>(bytes.size())) fail("short read");
    return parse(bytes, limits);
  } catch (const SafetensorsError& e) {
    throw SafetensorsError(path.string() + ": " + e.what());
  }
}

const TensorInfo* SafetensorsFile::find(std::string_view name) const {
  for (const auto& t : tensors_) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

std::vector<double> SafetensorsFile::values(const TensorInfo& t) const {
  std::vector<double> out(static_cast<std::size_t>(t.elements));
  const std::uint8_t* p = buffer_.data() + t.begin;
  if (t.dtype == Dtype::f32) {
    for (std::size_t i = 0; i < out.size(); ++i) {
      float f = 0.0F;
      std::memcpy(&f, p + 4 * i, 4);
      out[i] = static_cast<double>(f);
    }
  } else if (t.dtype == Dtype::f64) {
    for (std::size_t i = 0; i < out.size(); ++i) std::memcpy(&out[i], p + 8 * i, 8);
  } else {
    fail("tensor \"" + t.name + "\" has dtype " + std::string(dtype_name(t.dtype)) +
         "; only F32 and F64 are supported");
  }
  return out;
}

std::vector<std::uint8_t> encode_safetensors(const std::vector<TensorToWrite>& tensors,
                                             const std::map<std::string, std::string>& metadata) {
  json header = json::object();
  std::uint64_t offset = 0;
  for (const auto& t : tensors) {
    if (t.name.empty() || t.name == "__metadata__") fail("invalid tensor name \"" + t.name + "\"");
    if (header.contains(t.name)) fail("duplicate tensor name \"" + t.name + "\"");
    std::uint64_t elements = 1;
    for (auto d : t.shape) elements *= d;
    if (elements != t.values.size()) fail("tensor \"" + t.name + "\": values do not match the shape");
    const std::uint64_t bytes = elements * 4;
    header[t.name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  if (!metadata.empty()) {
    json m = json::object();
    for (const auto& [k, v] : metadata) m[k] = v;
    header["__metadata__"] = m;
  }
  std::string text = header.dump();
  while ((8 + text.size()) % 8 != 0) text.push_back(' ');
  std::vector<std::uint8_t> out(8 + text.size() + static_cast<std::size_t>(offset));
  const std::uint64_t n = text.size();
  for (int i = 0; i < 8; ++i) out[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(n >> (8 * i));
  std::memcpy(out.data() + 8, text.data(), text.size());
  std::uint8_t* p = out.data() + 8 + text.size();
  for (const auto& t : tensors) {
    // An empty tensor has no data pointer to copy from (memcpy from nullptr is undefined even for 0 bytes).
    if (!t.values.empty()) std::memcpy(p, t.values.data(), t.values.size() * 4);
    p += t.values.size() * 4;
  }
  return out;
}

void write_safetensors(const std::filesystem::path& path, const std::vector<TensorToWrite>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  const auto bytes = encode_safetensors(tensors, metadata);
  const auto tmp = std::filesystem::path(path.string() + ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) fail(path.string() + ": cannot open for writing");
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      fail(path.string() + ": write failed");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    fail(path.string() + ": cannot replace the file: " + ec.message());
  }
}

}  // namespace aero2::ctl
