// The fuzz entry points: one function per parser of hostile input, shared by the libFuzzer harnesses
// (scripts/fuzz.sh, clang, ASan+UBSan) and the replay driver that the normal build runs as a ctest test over
// every file of fuzz/corpus/<target>/ and the seed folders (no libFuzzer needed).
//
// Each entry point feeds the bytes through the same call the product uses and aborts on a contract breach:
// an exception of a type the parser does not promise, or a result that contradicts the input. A crash or a
// sanitizer report is a finding; an input that found one is kept in fuzz/corpus/<target>/.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace aero2::fuzz {

int config_reader(const std::uint8_t* data, std::size_t size);     // config::load_system_config_string
int safetensors(const std::uint8_t* data, std::size_t size);       // ctl::SafetensorsFile::parse
int control_request(const std::uint8_t* data, std::size_t size);   // daemon::parse_control_request
int can_frame(const std::uint8_t* data, std::size_t size);         // hal::classify / decode_*
int recording_reader(const std::uint8_t* data, std::size_t size);  // daemon::read_binary_recording

using Entry = int (*)(const std::uint8_t*, std::size_t);
// nullptr for an unknown name.
Entry find_target(std::string_view name);

}  // namespace aero2::fuzz
