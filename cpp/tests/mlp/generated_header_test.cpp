// Headers generated at build time by pinnpid-weights-to-header from the torch fixtures
// (cpp/tests/mlp/tests.cmake): they must rebuild the same model as loading the file, without
// file I/O or heap, and pass the file's test vector.
#include <string>

#include <gtest/gtest.h>

#include "manipulator_double.hpp"
#include "manipulator_float.hpp"
#include "mlp_test_support.hpp"
#include "msd_double.hpp"
#include "msd_float.hpp"
#include "pinnpid/weight_file.hpp"

namespace pinnpid {
namespace {

std::string fixture_path(const std::string& name) { return std::string(PINNPID_SOURCE_DIR) + "/cpp/tests/data/" + name; }

// Same parameters and same numbers as Net::from_weights on the file, bit for bit.
template <class Net>
void expect_same_model(const Net& generated, const Net& loaded, const MlpWeights& w) {
  EXPECT_TRUE(test::same_bits(generated.input_weight(), loaded.input_weight()));
  for (int l = 0; l + 1 < Net::kHiddenLayers; ++l) {
    EXPECT_TRUE(test::same_bits(generated.hidden_weight(l), loaded.hidden_weight(l)));
    EXPECT_TRUE(test::same_bits(generated.hidden_bias(l), loaded.hidden_bias(l)));
  }
  EXPECT_TRUE(test::same_bits(generated.output_weight(), loaded.output_weight()));
  EXPECT_TRUE(test::same_bits(generated.output_bias(), loaded.output_bias()));
  EXPECT_TRUE(test::same_bits(generated.input_scale(), loaded.input_scale()));
  EXPECT_TRUE(test::same_bits(generated.output_offset(), loaded.output_offset()));
  EXPECT_EQ(generated.output_form(), loaded.output_form());
  for (const MlpTestSample& sample : w.test_vector) {
    const typename Net::Input z = Eigen::Map<const Eigen::Matrix<double, Net::kInputSize, 1>>(sample.input.data())
                                      .template cast<typename Net::Scalar>();
    EXPECT_TRUE(test::same_bits(generated.forward(z), loaded.forward(z)));
    EXPECT_TRUE(test::same_bits(generated.jacobian(z), loaded.jacobian(z)));
  }
}

template <class Net>
Net& static_net() {
  static Net net;  // how an MCU would hold it: no heap, not on a small stack
  return net;
}

TEST(GeneratedHeaderTest, DoubleHeadersRebuildTheFileModelAndMatchTorch) {
  {
    auto& net = static_net<manipulator_double::Net>();
    ASSERT_TRUE(manipulator_double::load(net));
    manipulator_double::Net::Workspace ws;
    EXPECT_TRUE(manipulator_double::passes_test_vector(net, ws));
    EXPECT_LE(manipulator_double::test_vector_max_error(net, ws), 1e-12);  // torch's numbers
    const MlpWeights w = read_weight_file(fixture_path("manipulator_7x64x4x4.pinn"));
    expect_same_model(net, manipulator_double::Net::from_weights(w), w);
  }
  {
    auto& net = static_net<msd_double::Net>();
    ASSERT_TRUE(msd_double::load(net));
    msd_double::Net::Workspace ws;
    EXPECT_LE(msd_double::test_vector_max_error(net, ws), 1e-12);
    const MlpWeights w = read_weight_file(fixture_path("msd_4x32x3x2.pinn"));
    expect_same_model(net, msd_double::Net::from_weights(w), w);
  }
}

TEST(GeneratedHeaderTest, FloatHeadersRebuildTheFileModel) {
  static_assert(std::is_same<manipulator_float::Scalar, float>::value, "generated with --scalar float");
  {
    auto& net = static_net<manipulator_float::Net>();
    ASSERT_TRUE(manipulator_float::load(net));
    manipulator_float::Net::Workspace ws;
    EXPECT_TRUE(manipulator_float::passes_test_vector(net, ws));
    const MlpWeights w = read_weight_file(fixture_path("manipulator_7x64x4x4.pinn"));
    expect_same_model(net, manipulator_float::Net::from_weights(w), w);
  }
  {
    auto& net = static_net<msd_float::Net>();
    ASSERT_TRUE(msd_float::load(net));
    msd_float::Net::Workspace ws;
    EXPECT_TRUE(msd_float::passes_test_vector(net, ws));
    const MlpWeights w = read_weight_file(fixture_path("msd_4x32x3x2.pinn"));
    expect_same_model(net, msd_float::Net::from_weights(w), w);
  }
}

TEST(GeneratedHeaderTest, MetadataMatchesTheFile) {
  const MlpWeights w = read_weight_file(fixture_path("manipulator_7x64x4x4.pinn"));
  EXPECT_EQ(std::string(manipulator_double::kPlant), w.plant);
  EXPECT_EQ(std::string(manipulator_double::kDescription), w.description);
  EXPECT_EQ(std::string(manipulator_float::kTrainedScalar), w.trained_scalar);
  EXPECT_EQ(manipulator_double::kDt, w.dt);
  EXPECT_EQ(manipulator_float::kTMax, w.t_max);
  EXPECT_EQ(manipulator_double::kOutputForm, OutputForm::kInitialStateResidual);
  EXPECT_EQ(std::vector<double>(manipulator_double::kStateLower.begin(), manipulator_double::kStateLower.end()),
            w.state_lower);
  EXPECT_EQ(std::vector<double>(manipulator_float::kInputUpper.begin(), manipulator_float::kInputUpper.end()),
            w.input_upper);
  EXPECT_EQ(manipulator_double::kTestSamples, static_cast<int>(w.test_vector.size()));
  EXPECT_EQ(manipulator_double::kTestJacobians[3][27], w.test_vector[3].jacobian[27]);
  EXPECT_EQ(msd_float::kOutputForm, OutputForm::kPlain);
}

}  // namespace
}  // namespace pinnpid
