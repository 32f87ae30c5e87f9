// PlantFlow: the ZOH flow of a plant's own equations, x(t) = phi(t, x0, u), with the model
// interface of Mlp (z = [t, x0, u]), so that anything written for a PINN (AdaptivePid, the MPC
// baselines) can run on the exact model instead: the model-based alternative a user would pick
// if the equations were known.
//
// Method: Steps fixed steps of classical RK4 from 0 to t, with the variational equations
// dS/dt = f_x S, S(0) = [I 0], dT/dt = f_x T + f_u for the sensitivities d x / d x0 and
// d x / d u; d x / d t = f(x(t), u). Steps = 50 over 0.2 s keeps h * |lambda| <= 2 for the
// manipulator's stiffest friction mode (tanh(100 dbeta), lambda ~ -430 /s), inside RK4's
// stability region. The Coulomb jump of the manipulator's joint 2 (sign(dbeta)) is evaluated
// pointwise, not located: the flow is exact up to RK4's error away from dbeta = 0.
#pragma once

#include <Eigen/Core>

namespace pinnpid {

template <class Plant, int Steps = 50>
class PlantFlow {
 public:
  using Scalar = typename Plant::Scalar;
  static constexpr int N = Plant::kStateSize;
  static constexpr int M = Plant::kInputSize;
  static constexpr int kInputSize = 1 + N + M;
  static constexpr int kOutputSize = N;
  using Input = Eigen::Matrix<Scalar, kInputSize, 1>;
  using Output = Eigen::Matrix<Scalar, N, 1>;
  using Jacobian = Eigen::Matrix<Scalar, N, kInputSize>;
  struct Workspace {};

  explicit PlantFlow(const Plant& plant = Plant()) : plant_(plant) {}
  const Plant& plant() const noexcept { return plant_; }

  void forward(const Input& z, Output& y, Workspace&) const noexcept {
    using State = typename Plant::State;
    const typename Plant::Input u = z.template tail<M>();
    const Scalar h = z(0) / Scalar(Steps);
    State x = z.template segment<N>(1);
    for (int s = 0; s < Steps; ++s) {
      const State k1 = plant_.f(x, u);
      const State k2 = plant_.f(x + Scalar(0.5) * h * k1, u);
      const State k3 = plant_.f(x + Scalar(0.5) * h * k2, u);
      const State k4 = plant_.f(x + h * k3, u);
      x += h / Scalar(6) * (k1 + Scalar(2) * k2 + Scalar(2) * k3 + k4);
    }
    y = x;
  }

  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J, Workspace&) const noexcept {
    using State = typename Plant::State;
    using Sensitivity = Eigen::Matrix<Scalar, N, N + M>;  // d x / d [x0, u]
    const typename Plant::Input u = z.template tail<M>();
    const Scalar h = z(0) / Scalar(Steps);
    State x = z.template segment<N>(1);
    Sensitivity S = Sensitivity::Zero();
    S.template leftCols<N>().setIdentity();
    // d/dt [S_x S_u] = f_x [S_x S_u] + [0 f_u]
    const auto rate = [&](const State& xs, const Sensitivity& Ss, State& dx, Sensitivity& dS) {
      dx = plant_.f(xs, u);
      dS.noalias() = plant_.dfdx(xs, u) * Ss;
      dS.template rightCols<M>() += plant_.dfdu(xs, u);
    };
    State k1, k2, k3, k4;
    Sensitivity l1, l2, l3, l4;
    for (int s = 0; s < Steps; ++s) {
      rate(x, S, k1, l1);
      rate(x + Scalar(0.5) * h * k1, S + Scalar(0.5) * h * l1, k2, l2);
      rate(x + Scalar(0.5) * h * k2, S + Scalar(0.5) * h * l2, k3, l3);
      rate(x + h * k3, S + h * l3, k4, l4);
      x += h / Scalar(6) * (k1 + Scalar(2) * k2 + Scalar(2) * k3 + k4);
      S += h / Scalar(6) * (l1 + Scalar(2) * l2 + Scalar(2) * l3 + l4);
    }
    y = x;
    J.col(0) = plant_.f(x, u);
    J.template rightCols<N + M>() = S;
  }

 private:
  Plant plant_;
};

}  // namespace pinnpid
