// Numerical correctness of Mlp and DynamicMlp: Jacobians against finite differences, values
// against an independent long-double reference, and the agreements between the variants
// (fixed/dynamic, combined/separate calls, forward/reverse mode, float/double).
#include <algorithm>
#include <cmath>
#include <functional>
#include <random>
#include <type_traits>
#include <vector>

#include <gtest/gtest.h>

#include "mlp_test_support.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"

namespace pinnpid {
namespace {

using test::random_input;
using test::random_weights;
using test::same_bits;

using ManipulatorNet = Mlp<double, 7, 64, 4, 4>;
using ManipulatorNetF = Mlp<float, 7, 64, 4, 4>;
using MsdNet = Mlp<double, 4, 32, 3, 2>;
using MsdNetF = Mlp<float, 4, 32, 3, 2>;

constexpr OutputForm kForms[] = {OutputForm::kPlain, OutputForm::kInitialStateResidual};
constexpr int kPointsPerNet = 25;

template <class Net>
typename Net::Input to_input(const std::vector<double>& z) {
  typename Net::Input input;
  for (int j = 0; j < Net::kInputSize; ++j) input(j) = static_cast<typename Net::Scalar>(z[static_cast<std::size_t>(j)]);
  return input;
}

// max |a - b| / max |b| over all entries.
template <typename A, typename B>
double relative_error(const A& a, const B& b) {
  return (a.template cast<double>() - b.template cast<double>()).cwiseAbs().maxCoeff() /
         b.template cast<double>().cwiseAbs().maxCoeff();
}

// Fourth-order central differences (f(z-2h) - 8 f(z-h) + 8 f(z+h) - f(z+2h)) / 12h, with the
// step 1e-3 in the network's scaled input coordinates: truncation ~1e-12, rounding ~1e-13.
Eigen::MatrixXd central_differences(const std::function<Eigen::VectorXd(const Eigen::VectorXd&)>& f,
                                    const Eigen::VectorXd& z, const std::vector<double>& input_scale) {
  const Eigen::Index in = z.size();
  const Eigen::VectorXd y = f(z);
  Eigen::MatrixXd J(y.size(), in);
  for (Eigen::Index j = 0; j < in; ++j) {
    const double h = 1e-3 / std::fabs(input_scale[static_cast<std::size_t>(j)]);
    auto at = [&](double offset) {
      Eigen::VectorXd shifted = z;
      shifted(j) += offset;
      return f(shifted);
    };
    J.col(j) = (at(-2 * h) - 8 * at(-h) + 8 * at(h) - at(2 * h)) / (12 * h);
  }
  return J;
}

template <class Net>
void expect_jacobian_matches_finite_differences(const std::vector<int>& sizes, std::uint64_t seed) {
  for (const OutputForm form : kForms) {
    const MlpWeights w = random_weights(sizes, form, seed);
    const Net net = Net::from_weights(w);
    typename Net::Workspace ws;
    auto f = [&](const Eigen::VectorXd& z) -> Eigen::VectorXd {
      typename Net::Output y;
      net.forward(z, y, ws);
      return y;
    };
    std::mt19937_64 rng(seed + 1);
    double worst = 0.0;
    for (int point = 0; point < kPointsPerNet; ++point) {
      std::vector<double> z_values = random_input(w, rng);
      if (point == 0) z_values[0] = 0.0;  // t = 0, where the residual form switches its t-derivative
      const typename Net::Input z = to_input<Net>(z_values);
      typename Net::Jacobian J;
      net.jacobian(z, J, ws);
      const Eigen::MatrixXd reference = central_differences(f, z, w.input_scale);
      worst = std::max(worst, relative_error(J, reference));
    }
    EXPECT_LE(worst, 1e-7) << Net::type_name() << ", form " << static_cast<int>(form);
  }
}

TEST(MlpJacobianTest, ManipulatorShapeMatchesFiniteDifferences) {
  expect_jacobian_matches_finite_differences<ManipulatorNet>(test::manipulator_sizes(), 101);
}

TEST(MlpJacobianTest, MsdShapeMatchesFiniteDifferences) {
  expect_jacobian_matches_finite_differences<MsdNet>(test::msd_sizes(), 202);
}

// Widths that fill no SIMD packet exactly exercise every tail path of the kernels.
TEST(MlpJacobianTest, DynamicUnequalWidthsMatchFiniteDifferencesAndReference) {
  for (const OutputForm form : kForms) {
    const MlpWeights w = random_weights({6, 13, 7, 9, 3}, form, 303);
    const DynamicMlp<double> net = DynamicMlp<double>::from_weights(w);
    auto ws = net.make_workspace();
    auto f = [&](const Eigen::VectorXd& z) -> Eigen::VectorXd {
      Eigen::VectorXd y(net.output_size());
      net.forward(z, y, ws);
      return y;
    };
    std::mt19937_64 rng(304);
    for (int point = 0; point < kPointsPerNet; ++point) {
      const std::vector<double> z_values = random_input(w, rng);
      const Eigen::VectorXd z = Eigen::Map<const Eigen::VectorXd>(z_values.data(), 6);
      Eigen::VectorXd y(3);
      Eigen::MatrixXd J(3, 6), J_reverse(3, 6);
      net.forward_and_jacobian(z, y, J, ws);
      net.forward_and_jacobian_reverse(z, y, J_reverse, ws);
      EXPECT_LE(relative_error(J, central_differences(f, z, w.input_scale)), 1e-7);
      EXPECT_LE(relative_error(J_reverse, J), 1e-13);
      const test::LongVector y_ref = test::reference_forward(w, z_values);
      const test::LongVector J_ref = test::reference_jacobian(w, z_values);
      for (int i = 0; i < 3; ++i) {
        EXPECT_NEAR(y(i), static_cast<double>(y_ref[static_cast<std::size_t>(i)]), 1e-13 * std::max(1.0, std::fabs(y(i))));
        for (int j = 0; j < 6; ++j) {
          const double expected = static_cast<double>(J_ref[static_cast<std::size_t>(i * 6 + j)]);
          EXPECT_NEAR(J(i, j), expected, 1e-12 * std::max(1.0, std::fabs(expected)));
        }
      }
    }
  }
}

// The values (not just the Jacobian's consistency with them) against the independent
// long-double implementation: catches a wrong scaling or output form that FD cannot see.
template <class Net>
void expect_matches_reference(const std::vector<int>& sizes, std::uint64_t seed) {
  for (const OutputForm form : kForms) {
    const MlpWeights w = random_weights(sizes, form, seed);
    const Net net = Net::from_weights(w);
    typename Net::Workspace ws;
    std::mt19937_64 rng(seed + 7);
    double worst_output = 0.0, worst_jacobian = 0.0;
    for (int point = 0; point < kPointsPerNet; ++point) {
      const std::vector<double> z = random_input(w, rng);
      typename Net::Output y;
      typename Net::Jacobian J;
      net.forward_and_jacobian(to_input<Net>(z), y, J, ws);
      const test::LongVector y_ref = test::reference_forward(w, z);
      const test::LongVector J_ref = test::reference_jacobian(w, z);
      for (int i = 0; i < Net::kOutputSize; ++i) {
        const double expected_output = static_cast<double>(y_ref[static_cast<std::size_t>(i)]);
        worst_output = std::max(worst_output, test_vector_entry_error(y(i), expected_output));
        for (int j = 0; j < Net::kInputSize; ++j) {
          const double expected = static_cast<double>(J_ref[static_cast<std::size_t>(i * Net::kInputSize + j)]);
          worst_jacobian = std::max(worst_jacobian, test_vector_entry_error(J(i, j), expected));
        }
      }
    }
    EXPECT_LE(worst_output, 1e-13) << Net::type_name();
    EXPECT_LE(worst_jacobian, 1e-12) << Net::type_name();
  }
}

TEST(MlpEvaluationTest, ManipulatorShapeMatchesLongDoubleReference) {
  expect_matches_reference<ManipulatorNet>(test::manipulator_sizes(), 404);
}

TEST(MlpEvaluationTest, MsdShapeMatchesLongDoubleReference) {
  expect_matches_reference<MsdNet>(test::msd_sizes(), 505);
}

template <class Net>
void expect_entry_points_consistent(const std::vector<int>& sizes, std::uint64_t seed) {
  for (const OutputForm form : kForms) {
    const MlpWeights w = random_weights(sizes, form, seed);
    const Net net = Net::from_weights(w);
    typename Net::Workspace ws;
    std::mt19937_64 rng(seed + 3);
    for (int point = 0; point < kPointsPerNet; ++point) {
      const typename Net::Input z = to_input<Net>(random_input(w, rng));
      typename Net::Output y_forward, y_combined, y_reverse;
      typename Net::Jacobian J_separate, J_combined, J_reverse, J_reverse_only;
      net.forward(z, y_forward, ws);
      net.jacobian(z, J_separate, ws);
      net.forward_and_jacobian(z, y_combined, J_combined, ws);
      net.forward_and_jacobian_reverse(z, y_reverse, J_reverse, ws);
      net.jacobian_reverse(z, J_reverse_only, ws);
      EXPECT_TRUE(same_bits(y_forward, y_combined));
      EXPECT_TRUE(same_bits(J_separate, J_combined));
      EXPECT_TRUE(same_bits(y_forward, y_reverse));
      EXPECT_TRUE(same_bits(J_reverse, J_reverse_only));
      // Reverse mode associates the same products differently: rounding-level differences.
      const double reverse_tolerance = std::is_same<typename Net::Scalar, float>::value ? 1e-5 : 1e-13;
      EXPECT_LE(relative_error(J_reverse, J_combined), reverse_tolerance);
      // The overloads that make their own Workspace compute the same numbers.
      EXPECT_TRUE(same_bits(net.forward(z), y_forward));
      EXPECT_TRUE(same_bits(net.jacobian(z), J_separate));
      typename Net::Output y_stack;
      typename Net::Jacobian J_stack;
      net.forward_and_jacobian(z, y_stack, J_stack);
      EXPECT_TRUE(same_bits(y_stack, y_forward));
      EXPECT_TRUE(same_bits(J_stack, J_combined));
    }
  }
}

TEST(MlpEvaluationTest, ForwardAndJacobianEqualsSeparateCallsBitForBit) {
  expect_entry_points_consistent<ManipulatorNet>(test::manipulator_sizes(), 606);
  expect_entry_points_consistent<MsdNet>(test::msd_sizes(), 607);
  expect_entry_points_consistent<ManipulatorNetF>(test::manipulator_sizes(), 608);
  expect_entry_points_consistent<MsdNetF>(test::msd_sizes(), 609);
}

template <class Net>
void expect_fixed_equals_dynamic(const std::vector<int>& sizes, std::uint64_t seed) {
  using Scalar = typename Net::Scalar;
  using Vector = typename DynamicMlp<Scalar>::Vector;
  using Matrix = typename DynamicMlp<Scalar>::Matrix;
  for (const OutputForm form : kForms) {
    const MlpWeights w = random_weights(sizes, form, seed);
    const Net fixed = Net::from_weights(w);
    const DynamicMlp<Scalar> dynamic = DynamicMlp<Scalar>::from_weights(w);
    typename Net::Workspace fixed_ws;
    auto dynamic_ws = dynamic.make_workspace();
    std::mt19937_64 rng(seed + 5);
    for (int point = 0; point < kPointsPerNet; ++point) {
      const typename Net::Input z = to_input<Net>(random_input(w, rng));
      typename Net::Output y_fixed;
      typename Net::Jacobian J_fixed, J_fixed_reverse;
      fixed.forward_and_jacobian(z, y_fixed, J_fixed, fixed_ws);
      fixed.jacobian_reverse(z, J_fixed_reverse, fixed_ws);
      Vector y_dynamic(Net::kOutputSize), y_forward(Net::kOutputSize);
      Matrix J_dynamic(Net::kOutputSize, Net::kInputSize), J_dynamic_reverse(Net::kOutputSize, Net::kInputSize);
      dynamic.forward_and_jacobian(z, y_dynamic, J_dynamic, dynamic_ws);
      dynamic.forward_and_jacobian_reverse(z, y_forward, J_dynamic_reverse, dynamic_ws);
      ASSERT_TRUE(same_bits(Vector(y_fixed), y_dynamic)) << Net::type_name();
      ASSERT_TRUE(same_bits(Matrix(J_fixed), J_dynamic)) << Net::type_name();
      ASSERT_TRUE(same_bits(Matrix(J_fixed_reverse), J_dynamic_reverse)) << Net::type_name();
      dynamic.forward(z, y_forward, dynamic_ws);
      ASSERT_TRUE(same_bits(Vector(y_fixed), y_forward));
    }
  }
}

TEST(MlpEvaluationTest, FixedAndDynamicAreBitIdentical) {
  expect_fixed_equals_dynamic<ManipulatorNet>(test::manipulator_sizes(), 707);
  expect_fixed_equals_dynamic<MsdNet>(test::msd_sizes(), 708);
  expect_fixed_equals_dynamic<ManipulatorNetF>(test::manipulator_sizes(), 709);
  expect_fixed_equals_dynamic<MsdNetF>(test::msd_sizes(), 710);
}

// Relative to the magnitude of the double result: max |float - double| / max(1, max |double|).
template <class NetF, class NetD>
void expect_float_agrees_with_double(const std::vector<int>& sizes, std::uint64_t seed) {
  for (const OutputForm form : kForms) {
    const MlpWeights w = random_weights(sizes, form, seed);
    const NetF net_float = NetF::from_weights(w);
    const NetD net_double = NetD::from_weights(w);
    typename NetF::Workspace ws_float;
    typename NetD::Workspace ws_double;
    std::mt19937_64 rng(seed + 9);
    double worst_output = 0.0, worst_jacobian = 0.0;
    for (int point = 0; point < kPointsPerNet; ++point) {
      const std::vector<double> z = random_input(w, rng);
      typename NetF::Output y_float;
      typename NetF::Jacobian J_float;
      typename NetD::Output y_double;
      typename NetD::Jacobian J_double;
      net_float.forward_and_jacobian(to_input<NetF>(z), y_float, J_float, ws_float);
      net_double.forward_and_jacobian(to_input<NetD>(z), y_double, J_double, ws_double);
      worst_output = std::max(worst_output, (y_float.template cast<double>() - y_double).cwiseAbs().maxCoeff() /
                                                std::max(1.0, y_double.cwiseAbs().maxCoeff()));
      worst_jacobian = std::max(worst_jacobian, (J_float.template cast<double>() - J_double).cwiseAbs().maxCoeff() /
                                                    std::max(1.0, J_double.cwiseAbs().maxCoeff()));
    }
    EXPECT_LE(worst_output, 1e-5) << NetF::type_name();
    EXPECT_LE(worst_jacobian, 1e-5) << NetF::type_name();
  }
}

TEST(MlpEvaluationTest, FloatAgreesWithDoubleRelativeToMagnitude) {
  expect_float_agrees_with_double<ManipulatorNetF, ManipulatorNet>(test::manipulator_sizes(), 808);
  expect_float_agrees_with_double<MsdNetF, MsdNet>(test::msd_sizes(), 809);
}

// phi(0, x0, u) = x0 and d phi / d(x0, u) = [I 0] at t = 0, exactly, whatever the weights.
TEST(MlpEvaluationTest, ResidualFormIsExactAtTimeZero) {
  const MlpWeights w = random_weights(test::manipulator_sizes(), OutputForm::kInitialStateResidual, 909);
  const ManipulatorNet net = ManipulatorNet::from_weights(w);
  std::mt19937_64 rng(910);
  for (int point = 0; point < kPointsPerNet; ++point) {
    std::vector<double> z_values = random_input(w, rng);
    z_values[0] = 0.0;
    const ManipulatorNet::Input z = to_input<ManipulatorNet>(z_values);
    ManipulatorNet::Output y;
    ManipulatorNet::Jacobian J;
    net.forward_and_jacobian(z, y, J);
    EXPECT_TRUE(same_bits(ManipulatorNet::Output(z.segment<4>(1)), y));
    Eigen::Matrix<double, 4, 6> expected_state_and_input_columns = Eigen::Matrix<double, 4, 6>::Zero();
    expected_state_and_input_columns.leftCols<4>().setIdentity();
    EXPECT_TRUE(same_bits(Eigen::Matrix<double, 4, 6>(J.rightCols<6>()), expected_state_and_input_columns));
  }
}

TEST(MlpEvaluationTest, AssignedParametersAreTheWeightFileValues) {
  const MlpWeights w = random_weights(test::msd_sizes(), OutputForm::kPlain, 1001);
  const MsdNet net = MsdNet::from_weights(w);
  EXPECT_EQ(static_cast<std::size_t>(MsdNet::kParameterCount), flat_parameters(w).size());
  for (int i = 0; i < 32; ++i) {
    for (int j = 0; j < 4; ++j) EXPECT_EQ(net.input_weight()(i, j), w.weights[0][static_cast<std::size_t>(i * 4 + j)]);
    for (int j = 0; j < 32; ++j) {
      EXPECT_EQ(net.hidden_weight(1)(i, j), w.weights[2][static_cast<std::size_t>(i * 32 + j)]);
    }
    EXPECT_EQ(net.hidden_bias(0)(i), w.biases[1][static_cast<std::size_t>(i)]);
  }
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 32; ++j) EXPECT_EQ(net.output_weight()(i, j), w.weights[3][static_cast<std::size_t>(i * 32 + j)]);
    EXPECT_EQ(net.output_scale()(i), w.output_scale[static_cast<std::size_t>(i)]);
  }
  EXPECT_EQ(net.input_offset()(3), w.input_offset[3]);
  EXPECT_EQ(net.output_form(), OutputForm::kPlain);
  // A default-constructed model is the zero map.
  const MsdNet zero;
  EXPECT_TRUE(zero.forward(MsdNet::Input::Constant(0.7)).isZero(0.0));
}

TEST(MlpEvaluationTest, AssignParametersRejectsResidualFormThatDoesNotFit) {
  // In = 3 < 1 + Out = 4: z cannot hold [t, x0].
  Mlp<double, 3, 4, 1, 3> net;
  std::vector<double> parameters(decltype(net)::kParameterCount, 0.5), ones(3, 1.0);
  EXPECT_FALSE(net.assign_parameters(parameters.data(), ones.data(), ones.data(), ones.data(), ones.data(),
                                     OutputForm::kInitialStateResidual));
  EXPECT_TRUE(net.input_weight().isZero(0.0));  // unchanged
  EXPECT_TRUE(net.assign_parameters(parameters.data(), ones.data(), ones.data(), ones.data(), ones.data(),
                                    OutputForm::kPlain));
  EXPECT_EQ(net.input_weight()(1, 2), 0.5);
}

}  // namespace
}  // namespace pinnpid
