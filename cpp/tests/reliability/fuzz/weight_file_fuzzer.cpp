// libFuzzer target for the weight-file loader: parse_weight_file, then loading into a fixed-size
// and a runtime-sized network (which checks shapes and the embedded test vector). Every input
// must either load or be rejected with a WeightFileError; anything else (another exception, a
// crash, a sanitizer report, a hang) is a finding.
//
// The checksum line would stop almost every mutation before the parser proper, so the first
// byte picks a mode: odd, the rest of the input is taken as the file body and the correct
// checksum line is appended (exploring the parser and validator); even, the rest is the whole
// file (exploring the framing and checksum checks).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/weight_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  if (data[0] & 1) text += pinnpid::weight_file_checksum_line(text);
  try {
    const pinnpid::MlpWeights weights = pinnpid::parse_weight_file(text);
    try {
      (void)pinnpid::Mlp<double, 4, 32, 3, 2>::from_weights(weights);
    } catch (const pinnpid::WeightFileError&) {
    }
    try {
      (void)pinnpid::DynamicMlp<float>::from_weights(weights);
    } catch (const pinnpid::WeightFileError&) {
    }
  } catch (const pinnpid::WeightFileError& e) {
    if (std::string_view(e.what()).empty()) std::abort();  // every rejection names its problem
  }
  return 0;
}
