// C++ against numbers computed by torch (RTNeural style): tools/make_test_models.py builds
// random nets in torch float64, evaluates them (Jacobians with torch.func.jacfwd) and writes
// cpp/tests/data/*.pinn with python/train/weight_file.py. Here the C++ core must reproduce
// torch to 1e-12 and the C++ serializer must reproduce the Python writer's bytes.
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>

#include "mlp_test_support.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/weight_file.hpp"

namespace pinnpid {
namespace {

std::string fixture_path(const std::string& name) { return std::string(PINNPID_SOURCE_DIR) + "/cpp/tests/data/" + name; }

std::string file_bytes(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
}

// Largest test_vector_entry_error of `evaluate(z, y, J)` against the file's torch numbers.
template <class Net, class Evaluate>
double max_error_against_torch(const MlpWeights& w, Evaluate&& evaluate) {
  double worst = 0.0;
  for (const MlpTestSample& sample : w.test_vector) {
    const typename Net::Input z = Eigen::Map<const Eigen::Matrix<double, Net::kInputSize, 1>>(sample.input.data())
                                      .template cast<typename Net::Scalar>();
    typename Net::Output y;
    typename Net::Jacobian J;
    evaluate(z, y, J);
    for (int i = 0; i < Net::kOutputSize; ++i) {
      worst = std::max(worst, test_vector_entry_error(y(i), sample.output[static_cast<std::size_t>(i)]));
      for (int j = 0; j < Net::kInputSize; ++j) {
        const double expected = sample.jacobian[static_cast<std::size_t>(i * Net::kInputSize + j)];
        worst = std::max(worst, test_vector_entry_error(J(i, j), expected));
      }
    }
  }
  return worst;
}

template <class Net, class NetF>
void expect_reproduces_torch(const std::string& file, const std::vector<int>& sizes, OutputForm form) {
  const MlpWeights w = read_weight_file(fixture_path(file));
  ASSERT_EQ(w.layer_sizes, sizes);
  ASSERT_EQ(w.output_form, form);
  ASSERT_GE(w.test_vector.size(), 8u);
  const Net net = load_mlp<Net>(fixture_path(file));  // the loader's own test-vector check (1e-9)
  typename Net::Workspace ws;
  EXPECT_LE(max_error_against_torch<Net>(w, [&](const auto& z, auto& y, auto& J) { net.forward_and_jacobian(z, y, J, ws); }),
            1e-12);
  EXPECT_LE(max_error_against_torch<Net>(w, [&](const auto& z, auto& y, auto& J) {
              net.forward_and_jacobian_reverse(z, y, J, ws);
            }),
            1e-12);
  const DynamicMlp<double> dynamic = load_mlp<DynamicMlp<double>>(fixture_path(file));
  auto dynamic_ws = dynamic.make_workspace();
  EXPECT_LE(max_error_against_torch<Net>(w, [&](const auto& z, auto& y, auto& J) {
              Eigen::VectorXd y_dynamic(Net::kOutputSize);
              Eigen::MatrixXd J_dynamic(Net::kOutputSize, Net::kInputSize);
              dynamic.forward_and_jacobian(z, y_dynamic, J_dynamic, dynamic_ws);
              y = y_dynamic;
              J = J_dynamic;
            }),
            1e-12);
  // float evaluation passes the loader's float tolerance and stays within 1e-5 of torch
  // relative to max(1, |value|).
  const NetF net_float = load_mlp<NetF>(fixture_path(file));
  typename NetF::Workspace ws_float;
  EXPECT_LE(max_error_against_torch<NetF>(w, [&](const auto& z, auto& y, auto& J) {
              net_float.forward_and_jacobian(z, y, J, ws_float);
            }),
            1e-5);
}

TEST(TorchFixtureTest, ManipulatorNetReproducesTorch) {
  expect_reproduces_torch<Mlp<double, 7, 64, 4, 4>, Mlp<float, 7, 64, 4, 4>>(
      "manipulator_7x64x4x4.pinn", test::manipulator_sizes(), OutputForm::kInitialStateResidual);
}

TEST(TorchFixtureTest, MsdNetReproducesTorch) {
  expect_reproduces_torch<Mlp<double, 4, 32, 3, 2>, Mlp<float, 4, 32, 3, 2>>("msd_4x32x3x2.pinn", test::msd_sizes(),
                                                                              OutputForm::kPlain);
}

TEST(TorchFixtureTest, MetadataIsRead) {
  const MlpWeights manipulator = read_weight_file(fixture_path("manipulator_7x64x4x4.pinn"));
  EXPECT_EQ(manipulator.plant, "manipulator");
  EXPECT_EQ(manipulator.dt, 0.2);
  EXPECT_EQ(manipulator.t_max, 0.25);
  EXPECT_EQ(manipulator.trained_scalar, "float64");
  EXPECT_EQ(manipulator.state_upper, (std::vector<double>{3.0, 3.0, 3.0, 3.0}));
  EXPECT_EQ(manipulator.input_lower, (std::vector<double>{-0.48, -0.48}));
  const MlpWeights msd = read_weight_file(fixture_path("msd_4x32x3x2.pinn"));
  EXPECT_EQ(msd.plant, "msd");
  EXPECT_EQ(msd.trained_scalar, "float32");
  // float32-trained: every stored weight is a float.
  for (const auto& layer : msd.weights) {
    for (const double value : layer) EXPECT_EQ(static_cast<double>(static_cast<float>(value)), value);
  }
}

// The C++ serializer writes exactly the bytes of the Python writer (~15,000 numbers each).
TEST(TorchFixtureTest, CppSerializerReproducesPythonBytes) {
  for (const char* file : {"manipulator_7x64x4x4.pinn", "msd_4x32x3x2.pinn"}) {
    const std::string bytes = file_bytes(fixture_path(file));
    ASSERT_FALSE(bytes.empty()) << file;
    EXPECT_TRUE(serialize_weight_file(parse_weight_file(bytes)) == bytes) << file;
  }
}

}  // namespace
}  // namespace pinnpid
