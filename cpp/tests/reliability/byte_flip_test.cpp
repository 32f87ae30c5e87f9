// Every single-byte corruption of a valid weight file is either rejected at load with a
// WeightFileError, or (where the file still verifies: checksum, shapes, embedded test vector)
// loads to a model whose test vector passes. Two corruptions per byte: the lowest bit flipped
// (a digit becomes its neighbour, the subtle case) and all bits flipped (binary garbage).
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "pinnpid/mlp.hpp"
#include "pinnpid/weight_file.hpp"

namespace {

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

TEST(WeightFileByteFlips, EveryCorruptionIsRejectedOrVerified) {
  using Net = pinnpid::Mlp<double, 4, 32, 3, 2>;
  const std::string original = read_file(std::string(PINNPID_SOURCE_DIR) + "/models/msd.pinn");
  ASSERT_GT(original.size(), 1000u);
  ASSERT_NO_THROW(Net::from_weights(pinnpid::parse_weight_file(original)));
  long rejected = 0, verified = 0;
  for (unsigned char mask : {static_cast<unsigned char>(0x01), static_cast<unsigned char>(0xFF)}) {
    std::string corrupted = original;
    for (std::size_t i = 0; i < original.size(); ++i) {
      corrupted[i] = static_cast<char>(static_cast<unsigned char>(original[i]) ^ mask);
      try {
        // from_weights re-runs the embedded test vector through the network.
        const Net net = Net::from_weights(pinnpid::parse_weight_file(corrupted));
        (void)net;
        ++verified;
      } catch (const pinnpid::WeightFileError& e) {
        ++rejected;
        if (std::string(e.what()).empty()) ADD_FAILURE() << "empty message for byte " << i;
      } catch (const std::exception& e) {
        ADD_FAILURE() << "byte " << i << " mask " << int(mask) << ": not a WeightFileError: " << e.what();
      }
      corrupted[i] = original[i];
    }
  }
  std::printf("%zu bytes x 2 corruptions: %ld rejected, %ld loaded and verified\n", original.size(), rejected,
              verified);
  EXPECT_EQ(rejected + verified, 2 * static_cast<long>(original.size()));
}

}  // namespace
