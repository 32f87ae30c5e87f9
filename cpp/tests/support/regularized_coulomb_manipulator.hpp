// Test support: the manipulator with its Coulomb term 0.492 sign(dbeta) replaced by
// 0.492 tanh(dbeta / eps). Smooth and very stiff; as eps -> 0 its solutions tend to the Filippov
// (stick/slip) solution the simulator computes with its hybrid modes. It shares only the smooth
// part of the model with the hybrid description, so agreement checks the switching logic.
#pragma once

#include <Eigen/Dense>

#include <cmath>
#include <string>

#include "pinnpid/plants/two_link_manipulator.hpp"
#include "pinnpid/sim/ode_model.hpp"

namespace pinnpid::test_support {

class RegularizedCoulombManipulator final : public pinnpid::OdeModel {
 public:
  using Manipulator = TwoLinkManipulator<double>;

  explicit RegularizedCoulombManipulator(double eps) : eps_(eps) {}
  std::string name() const override { return "manipulator (tanh-regularised Coulomb)"; }
  int state_size() const override { return 4; }
  int input_size() const override { return 2; }

  void rhs(int, const ConstVectorRef& x, const ConstVectorRef& u,
           VectorRef xdot) const override {
    const Eigen::Vector4d state = x;
    const Eigen::Vector2d input = u;
    // kSmooth: the right-hand side without any Coulomb term.
    Eigen::Vector4d f = plant_.f_in_mode(state, input, Manipulator::kSmooth);
    f.tail<2>() += plant_.mass_matrix(state(1)).inverse() * coulomb(state(3));
    xdot = f;
  }

  void state_jacobian(int, const ConstVectorRef& x, const ConstVectorRef& u,
                      MatrixRef dfdx) const override {
    const Eigen::Vector4d state = x;
    const Eigen::Vector2d input = u;
    Eigen::Matrix4d jacobian = plant_.dfdx_in_mode(state, input, Manipulator::kSmooth);
    const Eigen::Matrix2d m_inverse = plant_.mass_matrix(state(1)).inverse();
    const Eigen::Vector2d torque = coulomb(state(3));
    // d(M^-1 v)/dbeta = -M^-1 dM/dbeta M^-1 v; d(M^-1 v)/ddbeta = M^-1 dv/ddbeta
    jacobian.block<2, 1>(2, 1) -=
        m_inverse * plant_.mass_matrix_derivative(state(1)) * m_inverse * torque;
    const double t = std::tanh(state(3) / eps_);
    jacobian.block<2, 1>(2, 3) +=
        m_inverse * Eigen::Vector2d(0.0, -plant_.coulomb_friction() * (1 - t * t) / eps_);
    dfdx = jacobian;
  }

 private:
  Eigen::Vector2d coulomb(double dbeta) const {
    return Eigen::Vector2d(0.0, -plant_.coulomb_friction() * std::tanh(dbeta / eps_));
  }
  Manipulator plant_;
  double eps_;
};

}  // namespace pinnpid::test_support
