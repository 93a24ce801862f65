// Replays files through a fuzz entry point without libFuzzer: `aero2_fuzz_replay TARGET PATH...` feeds every
// regular file under each PATH (folders recursively) to the target once. ctest runs it over
// fuzz/corpus/<target>/ (every input that ever found a defect) and the seeds, so `make test` keeps them
// fixed. A contract breach aborts (the test fails); exit 0 prints how many inputs were replayed.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <vector>

#include "aero2/base/log.hpp"
#include "fuzz_targets.hpp"

namespace {

void replay_file(aero2::fuzz::Entry entry, const std::filesystem::path& p, std::size_t& count) {
  std::ifstream in(p, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  spdlog::info("replay {} ({} bytes)", p.string(), bytes.size());
  entry(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  ++count;
}

}  // namespace

int main(int argc, char** argv) {
  aero2::log::init("aero2_fuzz_replay");
  if (argc < 3) {
    spdlog::error("usage: aero2_fuzz_replay TARGET PATH...");
    return 2;
  }
  const auto entry = aero2::fuzz::find_target(argv[1]);
  if (entry == nullptr) {
    spdlog::error("unknown target '{}'", argv[1]);
    return 2;
  }
  std::size_t count = 0;
  for (int i = 2; i < argc; ++i) {
    const std::filesystem::path root(argv[i]);
    if (std::filesystem::is_regular_file(root)) {
      replay_file(entry, root, count);
      continue;
    }
    if (!std::filesystem::is_directory(root)) {
      spdlog::error("{}: no such file or folder", argv[i]);
      return 2;
    }
    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::recursive_directory_iterator(root))
      if (e.is_regular_file()) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) replay_file(entry, f, count);
  }
  std::printf("%s: %zu inputs replayed, no contract breach\n", argv[1], count);
  return count > 0 ? 0 : 1;
}
