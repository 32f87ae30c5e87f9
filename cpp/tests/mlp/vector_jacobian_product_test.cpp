// The reverse-mode vector-Jacobian product equals J^T gy of the forward-mode Jacobian, for both
// output forms, double and float, and forward_traced gives forward's output.
#include <gtest/gtest.h>

#include <random>

#include "mlp_test_support.hpp"
#include "pinnpid/mlp.hpp"

namespace pinnpid {
namespace {

template <class Net>
void expect_vjp_matches_jacobian(OutputForm form, double tolerance) {
  const MlpWeights w = test::random_weights({Net::kInputSize, Net::kHiddenWidth, Net::kHiddenWidth, Net::kHiddenWidth,
                                             Net::kHiddenWidth, Net::kOutputSize},
                                            form, 17);
  static Net net;
  net = Net::from_weights(w);
  typename Net::Workspace ws;
  typename Net::Trace trace;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    typename Net::Input z;
    for (int i = 0; i < Net::kInputSize; ++i) z(i) = static_cast<typename Net::Scalar>(unit(rng));
    typename Net::Output gy;
    for (int i = 0; i < Net::kOutputSize; ++i) gy(i) = static_cast<typename Net::Scalar>(unit(rng));
    typename Net::Output y, y_traced;
    typename Net::Jacobian J;
    net.forward_and_jacobian(z, y, J, ws);
    net.forward_traced(z, y_traced, trace, ws);
    EXPECT_EQ(y, y_traced);
    typename Net::Input gz;
    net.vector_jacobian_product(z, trace, gy, gz);
    const typename Net::Input expected = J.transpose() * gy;
    const double scale = static_cast<double>(expected.cwiseAbs().maxCoeff());
    EXPECT_LE(static_cast<double>((gz - expected).cwiseAbs().maxCoeff()), tolerance * (1.0 + scale)) << "trial " << trial;
  }
}

TEST(VectorJacobianProduct, MatchesTheForwardModeJacobianDouble) {
  expect_vjp_matches_jacobian<Mlp<double, 7, 64, 4, 4>>(OutputForm::kInitialStateResidual, 1e-13);
  expect_vjp_matches_jacobian<Mlp<double, 7, 64, 4, 4>>(OutputForm::kPlain, 1e-13);
}

TEST(VectorJacobianProduct, MatchesTheForwardModeJacobianFloat) {
  expect_vjp_matches_jacobian<Mlp<float, 7, 64, 4, 4>>(OutputForm::kInitialStateResidual, 1e-5);
}

}  // namespace
}  // namespace pinnpid
