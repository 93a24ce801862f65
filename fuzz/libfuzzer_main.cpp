// libFuzzer's entry point for one target, chosen at compile time (-DAERO2_FUZZ_TARGET=config, ...):
// scripts/fuzz.sh builds one binary per target with clang -fsanitize=fuzzer,address,undefined.
#include <cstdlib>

#include "fuzz_targets.hpp"

#define AERO2_STR2(x) #x
#define AERO2_STR(x) AERO2_STR2(x)

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const aero2::fuzz::Entry entry = aero2::fuzz::find_target(AERO2_STR(AERO2_FUZZ_TARGET));
  if (entry == nullptr) std::abort();
  return entry(data, size);
}
