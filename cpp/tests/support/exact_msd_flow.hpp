// The exact ZOH flow of the mass-spring-damper M z'' + D z' + K z = u, with the model
// interface of Mlp (z = [t, z0, zdot0, u]): a "perfect PINN" for controller tests.
//   x(t) = Phi(t) x0 + Gamma(t) u,  [Phi Gamma; 0 1] = exp([A B; 0 0] t)
//   dx/dt = A x(t) + B u,  dx/dx0 = Phi,  dx/du = Gamma.
#pragma once

#include <Eigen/Core>
#include <unsupported/Eigen/MatrixFunctions>

namespace pinnpid_test {

template <typename ScalarType>
class ExactMsdFlow {
 public:
  using Scalar = ScalarType;
  static constexpr int kInputSize = 4;
  static constexpr int kOutputSize = 2;
  using Input = Eigen::Matrix<Scalar, 4, 1>;
  using Output = Eigen::Matrix<Scalar, 2, 1>;
  using Jacobian = Eigen::Matrix<Scalar, 2, 4>;
  struct Workspace {};

  ExactMsdFlow(double mass = 1.0, double damping = 0.5, double stiffness = 1.0) {
    a_ << 0.0, 1.0, -stiffness / mass, -damping / mass;
    b_ << 0.0, 1.0 / mass;
  }

  void forward(const Input& z, Output& y, Workspace&) const noexcept {
    Eigen::Matrix<double, 2, 2> phi;
    Eigen::Matrix<double, 2, 1> gamma;
    transition(static_cast<double>(z(0)), phi, gamma);
    const Eigen::Vector2d x0 = z.template segment<2>(1).template cast<double>();
    y = (phi * x0 + gamma * static_cast<double>(z(3))).template cast<Scalar>();
  }

  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J, Workspace&) const noexcept {
    Eigen::Matrix<double, 2, 2> phi;
    Eigen::Matrix<double, 2, 1> gamma;
    transition(static_cast<double>(z(0)), phi, gamma);
    const Eigen::Vector2d x0 = z.template segment<2>(1).template cast<double>();
    const double u = static_cast<double>(z(3));
    const Eigen::Vector2d x = phi * x0 + gamma * u;
    y = x.cast<Scalar>();
    J.col(0) = (a_ * x + b_ * u).cast<Scalar>();
    J.template block<2, 2>(0, 1) = phi.cast<Scalar>();
    J.col(3) = gamma.cast<Scalar>();
  }

 private:
  void transition(double t, Eigen::Matrix<double, 2, 2>& phi, Eigen::Matrix<double, 2, 1>& gamma) const {
    Eigen::Matrix3d augmented = Eigen::Matrix3d::Zero();
    augmented.block<2, 2>(0, 0) = a_ * t;
    augmented.block<2, 1>(0, 2) = b_ * t;
    const Eigen::Matrix3d e = augmented.exp();
    phi = e.block<2, 2>(0, 0);
    gamma = e.block<2, 1>(0, 2);
  }

  Eigen::Matrix<double, 2, 2> a_;
  Eigen::Matrix<double, 2, 1> b_;
};

}  // namespace pinnpid_test
