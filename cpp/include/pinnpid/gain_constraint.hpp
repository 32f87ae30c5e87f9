// Gain constraints g(F) > 0 for the stability-constrained variant of AdaptivePid (the paper's
// Sec. V-C). A constraint is any type with
//   static constexpr bool kActive;
//   Scalar value(const Scalar* gains, int count) const noexcept;
//   Scalar value_and_gradient(const Scalar* gains, int count, Scalar* gradient) const noexcept;
// where `gains` are the optimised gains in AdaptivePid's order. With kActive the optimiser adds
// the log barrier -(1/rho) log g(F) to Theta and never accepts a step to g(F) <= 0.
#pragma once

namespace pinnpid {

// No constraint: the plain regulariser Theta = ||F||^2.
struct NoGainConstraint {
  static constexpr bool kActive = false;
  template <typename Scalar>
  Scalar value(const Scalar*, int) const noexcept {
    return Scalar(1);
  }
  template <typename Scalar>
  Scalar value_and_gradient(const Scalar*, int count, Scalar* gradient) const noexcept {
    for (int i = 0; i < count; ++i) gradient[i] = Scalar(0);
    return Scalar(1);
  }
};

// Routh-Hurwitz condition of the mass-spring-damper M z'' + D z' + K z = u under the frozen PID
// u = Kp e + Ki int e + Kd de/dt: the closed loop M s^3 + (D + Kd) s^2 + (K + Kp) s + Ki is
// stable iff all coefficients are positive and g(F) = (Kd + D)(Kp + K) - M Ki > 0. Gains in
// the order [Kp, Ki, Kd] (GainStructure::kPerCoordinate of a scalar plant). With the gain box
// Kp, Ki, Kd >= 0 the coefficient conditions hold whenever Ki > 0, so g > 0 is the one that
// binds (Ki = 0 is the marginal PD case).
struct MsdRouthHurwitz {
  static constexpr bool kActive = true;
  double mass = 1.0;
  double damping = 0.5;
  double stiffness = 1.0;

  template <typename Scalar>
  Scalar value(const Scalar* gains, int) const noexcept {
    const Scalar kp = gains[0], ki = gains[1], kd = gains[2];
    return (kd + Scalar(damping)) * (kp + Scalar(stiffness)) - Scalar(mass) * ki;
  }
  template <typename Scalar>
  Scalar value_and_gradient(const Scalar* gains, int count, Scalar* gradient) const noexcept {
    const Scalar kp = gains[0], kd = gains[2];
    for (int i = 0; i < count; ++i) gradient[i] = Scalar(0);
    gradient[0] = kd + Scalar(damping);
    gradient[1] = -Scalar(mass);
    gradient[2] = kp + Scalar(stiffness);
    return value(gains, count);
  }
};

}  // namespace pinnpid
