// The 2-DOF manipulator of Nicodemus et al. 2022 (NKFB22, src/utils/system.py), the paper's
// main case study. Every constant below is the one in ../shared/REFERENCE.md section 3.
//
//   x = [alpha, beta, dalpha, dbeta]   alpha from vertical-up (ccw positive), beta relative to
//                                      link 1; alpha = beta = 0 is the upright (unstable) rest.
//   M(beta) [ddalpha; ddbeta] = -k + q + B u
//     M11 = J i^2 + 0.6215099724 cos(beta) + 0.9560375168565
//     M12 = M21 = J i + 0.3107549862 cos(beta) + 0.6608899068565
//     M22 = J i^2 + 0.6608899068565
//     k1 = -h sin(beta) (2 dalpha dbeta + dbeta^2),   k2 = h sin(beta) dalpha^2
//     q1 = g (1.626138 sin(alpha) + 1.72641659 sin(alpha + beta)) - F1(dalpha)
//     q2 = g 1.72641659 sin(alpha + beta) - F2(dbeta)
//     F1 = 3.924 tanh(5 v) + 10.838 tanh(10 v) + 2.236 tanh(20 v) + 76.556 v
//     F2 = 0.368 tanh(5 v) + 0.368 tanh(10 v) + 8.342 tanh(100 v) + 0.492 sign(v) + 56.231 v
//     B = diag(161, 161)
//
// f() is exactly this right-hand side with numpy's sign(0) = 0, so that it matches the Python
// reference (and the PINN physics loss) pointwise. dfdx()/dfdu() differentiate the smooth part;
// the sign term contributes nothing away from dbeta = 0.
//
// Joint-2 Coulomb friction as a hybrid system (what the CVODE simulator integrates)
// ------------------------------------------------------------------------------------
// 0.492 sign(dbeta) is discontinuous at dbeta = 0. Integrated naively at tight tolerance the
// step size collapses while the sign chatters (REFERENCE.md: LSODA at rtol 1e-9 made no
// progress in 20 minutes). The simulator instead integrates the Filippov solution, written as
// three smooth modes:
//   slip+  (kSlipPositive): the sign term is the constant +0.492;
//   slip-  (kSlipNegative): the sign term is the constant -0.492;
//   stick  (kStick):        joint 2 is locked: dbeta = 0 and ddbeta = 0; joint 1 moves with
//                           M11 ddalpha = r1.
// Here r = -k + q_smooth + B u is the generalized force without the Coulomb term. Holding
// ddbeta = 0 with joint 1 free needs the joint-2 friction torque
//   lambda = r2 - M21 r1 / M11                          (stick_friction_torque()),
// since M [ddalpha; 0] = r - [0; lambda]. Because (M^-1)_22 > 0, the joint-2 acceleration in a
// slip mode with sign s is (M^-1)_22 (lambda - 0.492 s): both one-sided vector fields point into
// dbeta = 0 exactly when |lambda| < 0.492, which is the Filippov sliding (stick) condition, and
// the sliding vector field is the stick mode above.
// Mode changes are found by CVODE root finding on the switching functions:
//   slip+: dbeta (crossing downwards only),  slip-: dbeta (crossing upwards only),
//   stick: lambda - c' (upwards -> slip+), lambda + c' (downwards -> slip-),
// with c' = 0.492 (1 + 1e-10) (stick_limit(): a margin above rounding).
// At a root in a slip mode dbeta is set to 0 (it is zero to within the root tolerance) and
// |lambda| <= c' gives stick, otherwise slip in the direction of sign(lambda). At the start of
// an interval the mode comes from the state: dbeta > 0 slip+, dbeta < 0 slip-, dbeta == 0 the
// stick test. With zero Coulomb coefficient (e.g. without_friction()) there is a single smooth
// mode (kSmooth) and no switching function.
#pragma once

#include <Eigen/Core>

#include <array>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "pinnpid/plants/box.hpp"

namespace pinnpid {

struct TwoLinkManipulatorParams {
  double gravity = 9.80665;        // g (scipy.constants.g)
  double motor_inertia = 0.00005267;  // J
  double gear_ratio = 161.0;       // i
  double coriolis = 0.3107549862;  // h in k1, k2
  // Inertia matrix coefficients (see the header comment for where each appears).
  double m11_cos = 0.6215099724;
  double m11_constant = 0.9560375168565;
  double m12_cos = 0.3107549862;
  double m12_constant = 0.6608899068565;
  double m22_constant = 0.6608899068565;
  // q1 = g (gravity_link1 sin(alpha) + gravity_link2 sin(alpha+beta)), q2 = g gravity_link2 ...
  double gravity_link1 = 1.626138;
  double gravity_link2 = 1.72641659;
  // F1 = sum_j friction1_tanh_gain[j] tanh(friction1_tanh_rate[j] v) + friction1_viscous v
  std::array<double, 3> friction1_tanh_gain{{3.924, 10.838, 2.236}};
  std::array<double, 3> friction1_tanh_rate{{5.0, 10.0, 20.0}};
  double friction1_viscous = 76.556;
  // F2 = sum_j friction2_tanh_gain[j] tanh(friction2_tanh_rate[j] v) + friction2_coulomb sign(v)
  //      + friction2_viscous v
  std::array<double, 3> friction2_tanh_gain{{0.368, 0.368, 8.342}};
  std::array<double, 3> friction2_tanh_rate{{5.0, 10.0, 100.0}};
  double friction2_coulomb = 0.492;
  double friction2_viscous = 56.231;
  // B = diag(input_gain1, input_gain2)
  double input_gain1 = 161.0;
  double input_gain2 = 161.0;
  // |u_i| <= input_bound (the training / actuator box)
  double input_bound = 0.5;

  // The frictionless plant (all friction gains zero), a conservative system for u = 0.
  static TwoLinkManipulatorParams without_friction() {
    TwoLinkManipulatorParams params;
    params.friction1_tanh_gain = {{0.0, 0.0, 0.0}};
    params.friction1_viscous = 0.0;
    params.friction2_tanh_gain = {{0.0, 0.0, 0.0}};
    params.friction2_coulomb = 0.0;
    params.friction2_viscous = 0.0;
    return params;
  }

  // Every parameter under a stable snake_case name (array entries get suffixes _0, _1, _2):
  // fn(name, value) with value a reference into `self` (const or not). The bindings read and
  // set parameters by these names, so the training code never retypes a constant
  // (plants/named_parameters.hpp).
  template <class Self, class Fn>
  static void for_each(Self& self, Fn&& fn) {
    fn("gravity", self.gravity);
    fn("motor_inertia", self.motor_inertia);
    fn("gear_ratio", self.gear_ratio);
    fn("coriolis", self.coriolis);
    fn("m11_cos", self.m11_cos);
    fn("m11_constant", self.m11_constant);
    fn("m12_cos", self.m12_cos);
    fn("m12_constant", self.m12_constant);
    fn("m22_constant", self.m22_constant);
    fn("gravity_link1", self.gravity_link1);
    fn("gravity_link2", self.gravity_link2);
    const auto array = [&fn](const char* name, auto& values) {
      for (std::size_t j = 0; j < values.size(); ++j) fn(std::string(name) + "_" + std::to_string(j), values[j]);
    };
    array("friction1_tanh_gain", self.friction1_tanh_gain);
    array("friction1_tanh_rate", self.friction1_tanh_rate);
    fn("friction1_viscous", self.friction1_viscous);
    array("friction2_tanh_gain", self.friction2_tanh_gain);
    array("friction2_tanh_rate", self.friction2_tanh_rate);
    fn("friction2_coulomb", self.friction2_coulomb);
    fn("friction2_viscous", self.friction2_viscous);
    fn("input_gain1", self.input_gain1);
    fn("input_gain2", self.input_gain2);
    fn("input_bound", self.input_bound);
  }
};

template <typename Scalar_ = double>
class TwoLinkManipulator {
 public:
  using Scalar = Scalar_;
  static constexpr int kStateSize = 4;
  static constexpr int kInputSize = 2;
  using State = Eigen::Matrix<Scalar, kStateSize, 1>;
  using Input = Eigen::Matrix<Scalar, kInputSize, 1>;
  using StateJacobian = Eigen::Matrix<Scalar, kStateSize, kStateSize>;
  using InputJacobian = Eigen::Matrix<Scalar, kStateSize, kInputSize>;
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Matrix2 = Eigen::Matrix<Scalar, 2, 2>;
  using Params = TwoLinkManipulatorParams;

  // Modes of the hybrid (stick/slip) description; see the header comment.
  static constexpr int kSlipNegative = 0;
  static constexpr int kStick = 1;
  static constexpr int kSlipPositive = 2;
  static constexpr int kSmooth = 3;  // no Coulomb term at all (friction2_coulomb == 0)
  static constexpr int kModeCount = 4;
  static constexpr int kMaxSwitchingFunctions = 2;
  using SwitchingValues = Eigen::Matrix<Scalar, kMaxSwitchingFunctions, 1>;
  using SwitchingDirections = Eigen::Matrix<int, kMaxSwitchingFunctions, 1>;

  explicit TwoLinkManipulator(const TwoLinkManipulatorParams& params = {})
      : params_(params), k_(params) {}

  const TwoLinkManipulatorParams& params() const noexcept { return params_; }

  static constexpr const char* name() noexcept { return "manipulator"; }

  static Box<Scalar, kStateSize> state_box() {
    const Scalar pi = Scalar(3.141592653589793238462643383279502884);
    const Scalar v = Scalar(2.5);
    return {State(-pi, -pi, -v, -v), State(pi, pi, v, v)};
  }
  // The training box |u_i| <= 0.5 of REFERENCE.md (default input_bound).
  static Box<Scalar, kInputSize> input_box() {
    const Scalar bound = Scalar(TwoLinkManipulatorParams{}.input_bound);
    return {Input::Constant(-bound), Input::Constant(bound)};
  }

  // ---------------------------------------------------------------- model pieces
  Matrix2 mass_matrix(Scalar beta) const noexcept {
    using std::cos;
    const Scalar cb = cos(beta);
    Matrix2 m;
    m(0, 0) = k_.m11_offset + k_.m11_cos * cb;
    m(0, 1) = k_.m12_offset + k_.m12_cos * cb;
    m(1, 0) = m(0, 1);
    m(1, 1) = k_.m22;
    return m;
  }

  // dM/dbeta (M does not depend on alpha).
  Matrix2 mass_matrix_derivative(Scalar beta) const noexcept {
    using std::sin;
    const Scalar sb = sin(beta);
    Matrix2 dm;
    dm(0, 0) = -k_.m11_cos * sb;
    dm(0, 1) = -k_.m12_cos * sb;
    dm(1, 0) = dm(0, 1);
    dm(1, 1) = Scalar(0);
    return dm;
  }

  // Friction torques without the Coulomb term of joint 2 (smooth in the velocity).
  Scalar joint1_friction(Scalar dalpha) const noexcept {
    return tanh_friction(k_.friction1_gain, k_.friction1_rate, k_.friction1_viscous, dalpha);
  }
  Scalar joint2_smooth_friction(Scalar dbeta) const noexcept {
    return tanh_friction(k_.friction2_gain, k_.friction2_rate, k_.friction2_viscous, dbeta);
  }
  Scalar joint1_friction_derivative(Scalar dalpha) const noexcept {
    return tanh_friction_derivative(k_.friction1_gain, k_.friction1_rate, k_.friction1_viscous,
                                    dalpha);
  }
  Scalar joint2_smooth_friction_derivative(Scalar dbeta) const noexcept {
    return tanh_friction_derivative(k_.friction2_gain, k_.friction2_rate, k_.friction2_viscous,
                                    dbeta);
  }
  Scalar coulomb_friction() const noexcept { return k_.friction2_coulomb; }
  // The stick test's limit on |lambda|: c raised by a margin far above rounding and far below
  // anything physical. Without it, at |lambda| within rounding of c both one-sided vector fields
  // run along dbeta = 0 to within rounding, the slip mode's dbeta leaves 0 with the wrong sign,
  // and the switching went round slip -> slip (or stick -> slip -> stick) with t not moving
  // (ManipulatorSimulation.InputAtTheBreakawayLevelIntegratesWithoutChattering). With it, a
  // slip mode is entered only with |lambda| - c >= 1e-10 c, so its dbeta grows with the
  // right sign; the breakaway comes when lambda has risen by 1e-10 c more.
  Scalar stick_limit() const noexcept { return k_.friction2_coulomb * Scalar(1 + 1e-10); }

  // numpy's sign: sign(0) = 0.
  static Scalar sign(Scalar v) noexcept {
    return v > Scalar(0) ? Scalar(1) : (v < Scalar(0) ? Scalar(-1) : Scalar(0));
  }

  // r = -k + q + B u without the Coulomb term: the right-hand side of M ddq = r - [0; c s].
  Vector2 smooth_generalized_force(const State& x, const Input& u) const noexcept {
    return smooth_force(x, u, Trig(x));
  }

  // The joint-2 friction torque that keeps ddbeta = 0 with joint 1 free, at the state x with
  // dbeta replaced by 0 (the stick manifold): lambda = r2 - M21 r1 / M11.
  Scalar stick_friction_torque(const State& x, const Input& u) const noexcept {
    const State on_manifold(x(0), x(1), x(2), Scalar(0));
    const Trig trig(on_manifold);
    const Vector2 r = smooth_force(on_manifold, u, trig);
    const Matrix2 m = mass_matrix_from(trig);
    return r(1) - m(1, 0) * r(0) / m(0, 0);
  }

  // Kinetic plus potential energy; the gravity terms of q are -dV/dq of
  // V = g (gravity_link1 cos(alpha) + gravity_link2 cos(alpha + beta)).
  Scalar energy(const State& x) const noexcept {
    using std::cos;
    const Vector2 dq(x(2), x(3));
    const Scalar kinetic = Scalar(0.5) * dq.dot(mass_matrix(x(1)) * dq);
    const Scalar potential =
        k_.gravity * (k_.gravity_link1 * cos(x(0)) + k_.gravity_link2 * cos(x(0) + x(1)));
    return kinetic + potential;
  }

  // ---------------------------------------------------------------- the plant as in NKFB22
  State f(const State& x, const Input& u) const noexcept {
    return slip_rhs(x, u, sign(x(3)));
  }

  StateJacobian dfdx(const State& x, const Input& u) const noexcept {
    return slip_dfdx(x, u, sign(x(3)));
  }

  InputJacobian dfdu(const State& x, const Input& /*u*/) const noexcept {
    return slip_dfdu(Trig(x));
  }

  // ---------------------------------------------------------------- hybrid description
  static constexpr const char* mode_name(int mode) noexcept {
    switch (mode) {
      case kSlipNegative: return "slip-";
      case kStick: return "stick";
      case kSlipPositive: return "slip+";
      case kSmooth: return "smooth";
      default: return "invalid";
    }
  }

  int initial_mode(const State& x, const Input& u) const noexcept {
    if (!has_coulomb_friction()) return kSmooth;
    if (x(3) > Scalar(0)) return kSlipPositive;
    if (x(3) < Scalar(0)) return kSlipNegative;
    return mode_on_stick_manifold(x, u);
  }

  State f_in_mode(const State& x, const Input& u, int mode) const noexcept {
    switch (mode) {
      case kSlipPositive: return slip_rhs(x, u, Scalar(1));
      case kSlipNegative: return slip_rhs(x, u, Scalar(-1));
      case kStick: return stick_rhs(x, u);
      default: return slip_rhs(x, u, Scalar(0));
    }
  }

  StateJacobian dfdx_in_mode(const State& x, const Input& u, int mode) const noexcept {
    switch (mode) {
      case kSlipPositive: return slip_dfdx(x, u, Scalar(1));
      case kSlipNegative: return slip_dfdx(x, u, Scalar(-1));
      case kStick: return stick_dfdx(x, u);
      default: return slip_dfdx(x, u, Scalar(0));
    }
  }

  InputJacobian dfdu_in_mode(const State& x, const Input& /*u*/, int mode) const noexcept {
    if (mode == kStick) {
      const Trig trig(x);
      InputJacobian jacobian = InputJacobian::Zero();
      jacobian(2, 0) = k_.input_gain1 / mass_matrix_from(trig)(0, 0);
      return jacobian;
    }
    return slip_dfdu(Trig(x));
  }

  // Switching functions of `mode`; unused slots hold a constant 1, which never crosses zero.
  SwitchingValues switching_functions(const State& x, const Input& u, int mode) const noexcept {
    switch (mode) {
      case kSlipPositive:
      case kSlipNegative: return SwitchingValues(x(3), Scalar(1));
      case kStick: {
        const Scalar lambda = stick_friction_torque(x, u);
        const Scalar limit = stick_limit();
        return SwitchingValues(lambda - limit, lambda + limit);
      }
      default: return SwitchingValues(Scalar(1), Scalar(1));
    }
  }

  // CVODE root directions: +1 only upward crossings, -1 only downward, 0 both.
  static SwitchingDirections switching_directions(int mode) noexcept {
    switch (mode) {
      case kSlipPositive: return SwitchingDirections(-1, 0);
      case kSlipNegative: return SwitchingDirections(1, 0);
      case kStick: return SwitchingDirections(1, -1);
      default: return SwitchingDirections(0, 0);
    }
  }

  // The mode after switching function(s) `fired` of `mode` reached zero at state x; projects x
  // onto the switching surface (dbeta = 0), which it lies on to within the root tolerance.
  int mode_after_switch(int mode, const SwitchingDirections& fired, State& x,
                        const Input& u) const noexcept {
    x(3) = Scalar(0);
    if (mode == kStick) {
      // The fired function, not a fresh |lambda| test, decides: at the root lambda equals
      // +/-c up to rounding, and re-deciding could keep the joint stuck.
      if (fired(0) != 0) return kSlipPositive;
      if (fired(1) != 0) return kSlipNegative;
      return kStick;
    }
    return mode_on_stick_manifold(x, u);
  }

  bool has_coulomb_friction() const noexcept { return k_.friction2_coulomb != Scalar(0); }

 private:
  // Parameters cast to Scalar once, so evaluations do no conversions.
  struct Coefficients {
    explicit Coefficients(const TwoLinkManipulatorParams& p)
        : gravity(Scalar(p.gravity)),
          coriolis(Scalar(p.coriolis)),
          m11_cos(Scalar(p.m11_cos)),
          m11_offset(Scalar(p.motor_inertia * (p.gear_ratio * p.gear_ratio) + p.m11_constant)),
          m12_cos(Scalar(p.m12_cos)),
          m12_offset(Scalar(p.motor_inertia * p.gear_ratio + p.m12_constant)),
          m22(Scalar(p.motor_inertia * (p.gear_ratio * p.gear_ratio) + p.m22_constant)),
          gravity_link1(Scalar(p.gravity_link1)),
          gravity_link2(Scalar(p.gravity_link2)),
          friction1_viscous(Scalar(p.friction1_viscous)),
          friction2_viscous(Scalar(p.friction2_viscous)),
          friction2_coulomb(Scalar(p.friction2_coulomb)),
          input_gain1(Scalar(p.input_gain1)),
          input_gain2(Scalar(p.input_gain2)) {
      for (std::size_t j = 0; j < 3; ++j) {
        friction1_gain[j] = Scalar(p.friction1_tanh_gain[j]);
        friction1_rate[j] = Scalar(p.friction1_tanh_rate[j]);
        friction2_gain[j] = Scalar(p.friction2_tanh_gain[j]);
        friction2_rate[j] = Scalar(p.friction2_tanh_rate[j]);
      }
    }
    Scalar gravity, coriolis;
    // The constant parts include the reflected motor inertia J i^2 (J i for M12).
    Scalar m11_cos, m11_offset, m12_cos, m12_offset, m22;
    Scalar gravity_link1, gravity_link2;
    std::array<Scalar, 3> friction1_gain, friction1_rate, friction2_gain, friction2_rate;
    Scalar friction1_viscous, friction2_viscous, friction2_coulomb;
    Scalar input_gain1, input_gain2;
  };

  // The trigonometric values every evaluation needs, computed once.
  struct Trig {
    explicit Trig(const State& x) noexcept {
      using std::cos;
      using std::sin;
      sin_alpha = sin(x(0));
      cos_alpha = cos(x(0));
      sin_beta = sin(x(1));
      cos_beta = cos(x(1));
      sin_sum = sin(x(0) + x(1));
      cos_sum = cos(x(0) + x(1));
    }
    Scalar sin_alpha, cos_alpha, sin_beta, cos_beta, sin_sum, cos_sum;
  };

  static Scalar tanh_friction(const std::array<Scalar, 3>& gain, const std::array<Scalar, 3>& rate,
                              Scalar viscous, Scalar v) noexcept {
    using std::tanh;
    return gain[0] * tanh(rate[0] * v) + gain[1] * tanh(rate[1] * v) +
           gain[2] * tanh(rate[2] * v) + viscous * v;
  }

  static Scalar tanh_friction_derivative(const std::array<Scalar, 3>& gain,
                                         const std::array<Scalar, 3>& rate, Scalar viscous,
                                         Scalar v) noexcept {
    using std::tanh;
    Scalar derivative = viscous;
    for (std::size_t j = 0; j < 3; ++j) {
      const Scalar t = tanh(rate[j] * v);
      derivative += gain[j] * rate[j] * (Scalar(1) - t * t);
    }
    return derivative;
  }

  Matrix2 mass_matrix_from(const Trig& trig) const noexcept {
    Matrix2 m;
    m(0, 0) = k_.m11_offset + k_.m11_cos * trig.cos_beta;
    m(0, 1) = k_.m12_offset + k_.m12_cos * trig.cos_beta;
    m(1, 0) = m(0, 1);
    m(1, 1) = k_.m22;
    return m;
  }

  Vector2 smooth_force(const State& x, const Input& u, const Trig& trig) const noexcept {
    const Scalar dalpha = x(2);
    const Scalar dbeta = x(3);
    const Scalar h_sin = k_.coriolis * trig.sin_beta;
    const Scalar gravity2 = k_.gravity * k_.gravity_link2 * trig.sin_sum;
    const Scalar gravity1 = k_.gravity * k_.gravity_link1 * trig.sin_alpha + gravity2;
    // -k1 = h sin(beta) (2 dalpha dbeta + dbeta^2), -k2 = -h sin(beta) dalpha^2
    return Vector2(h_sin * (Scalar(2) * dalpha * dbeta + dbeta * dbeta) + gravity1 -
                       joint1_friction(dalpha) + k_.input_gain1 * u(0),
                   -h_sin * dalpha * dalpha + gravity2 - joint2_smooth_friction(dbeta) +
                       k_.input_gain2 * u(1));
  }

  // ddq = M^-1 rhs for the symmetric 2x2 M, written out (no allocation, no pivoting needed:
  // M is positive definite).
  static Vector2 solve_mass(const Matrix2& m, const Vector2& rhs) noexcept {
    const Scalar det = m(0, 0) * m(1, 1) - m(0, 1) * m(0, 1);
    return Vector2((m(1, 1) * rhs(0) - m(0, 1) * rhs(1)) / det,
                   (m(0, 0) * rhs(1) - m(0, 1) * rhs(0)) / det);
  }

  static Matrix2 inverse_mass(const Matrix2& m) noexcept {
    const Scalar det = m(0, 0) * m(1, 1) - m(0, 1) * m(0, 1);
    Matrix2 inverse;
    inverse(0, 0) = m(1, 1) / det;
    inverse(0, 1) = -m(0, 1) / det;
    inverse(1, 0) = inverse(0, 1);
    inverse(1, 1) = m(0, 0) / det;
    return inverse;
  }

  // The right-hand side with the Coulomb sign fixed to `coulomb_sign` (+1, -1 or 0).
  State slip_rhs(const State& x, const Input& u, Scalar coulomb_sign) const noexcept {
    const Trig trig(x);
    Vector2 force = smooth_force(x, u, trig);
    force(1) -= k_.friction2_coulomb * coulomb_sign;
    const Vector2 ddq = solve_mass(mass_matrix_from(trig), force);
    return State(x(2), x(3), ddq(0), ddq(1));
  }

  StateJacobian slip_dfdx(const State& x, const Input& u, Scalar coulomb_sign) const noexcept {
    const Trig trig(x);
    const Scalar dalpha = x(2);
    const Scalar dbeta = x(3);
    const Matrix2 m = mass_matrix_from(trig);
    const Matrix2 m_inverse = inverse_mass(m);
    Vector2 force = smooth_force(x, u, trig);
    force(1) -= k_.friction2_coulomb * coulomb_sign;
    const Vector2 ddq = m_inverse * force;

    const Scalar g_cos2 = k_.gravity * k_.gravity_link2 * trig.cos_sum;
    const Scalar g_cos1 = k_.gravity * k_.gravity_link1 * trig.cos_alpha + g_cos2;
    const Scalar h_sin = k_.coriolis * trig.sin_beta;
    const Scalar h_cos = k_.coriolis * trig.cos_beta;
    // d force / d [alpha, beta, dalpha, dbeta]
    Eigen::Matrix<Scalar, 2, 4> dforce;
    dforce(0, 0) = g_cos1;
    dforce(0, 1) = h_cos * (Scalar(2) * dalpha * dbeta + dbeta * dbeta) + g_cos2;
    dforce(0, 2) = Scalar(2) * h_sin * dbeta - joint1_friction_derivative(dalpha);
    dforce(0, 3) = Scalar(2) * h_sin * (dalpha + dbeta);
    dforce(1, 0) = g_cos2;
    dforce(1, 1) = -h_cos * dalpha * dalpha + g_cos2;
    dforce(1, 2) = Scalar(-2) * h_sin * dalpha;
    dforce(1, 3) = -joint2_smooth_friction_derivative(dbeta);
    // d(M^-1 w)/dbeta = M^-1 (dw/dbeta - dM/dbeta M^-1 w)
    Matrix2 dm;
    dm(0, 0) = -k_.m11_cos * trig.sin_beta;
    dm(0, 1) = -k_.m12_cos * trig.sin_beta;
    dm(1, 0) = dm(0, 1);
    dm(1, 1) = Scalar(0);
    dforce.col(1) -= dm * ddq;

    StateJacobian jacobian = StateJacobian::Zero();
    jacobian(0, 2) = Scalar(1);
    jacobian(1, 3) = Scalar(1);
    jacobian.template bottomRows<2>() = m_inverse * dforce;
    return jacobian;
  }

  InputJacobian slip_dfdu(const Trig& trig) const noexcept {
    const Matrix2 m_inverse = inverse_mass(mass_matrix_from(trig));
    InputJacobian jacobian = InputJacobian::Zero();
    jacobian.template bottomRows<2>().col(0) = m_inverse.col(0) * k_.input_gain1;
    jacobian.template bottomRows<2>().col(1) = m_inverse.col(1) * k_.input_gain2;
    return jacobian;
  }

  // Stick mode: a function of (alpha, beta, dalpha) only; dbeta is held at 0.
  State stick_rhs(const State& x, const Input& u) const noexcept {
    const State on_manifold(x(0), x(1), x(2), Scalar(0));
    const Trig trig(on_manifold);
    const Scalar r1 = smooth_force(on_manifold, u, trig)(0);
    const Scalar m11 = mass_matrix_from(trig)(0, 0);
    return State(x(2), Scalar(0), r1 / m11, Scalar(0));
  }

  StateJacobian stick_dfdx(const State& x, const Input& u) const noexcept {
    const State on_manifold(x(0), x(1), x(2), Scalar(0));
    const Trig trig(on_manifold);
    const Scalar r1 = smooth_force(on_manifold, u, trig)(0);
    const Scalar m11 = mass_matrix_from(trig)(0, 0);
    const Scalar g_cos2 = k_.gravity * k_.gravity_link2 * trig.cos_sum;
    const Scalar g_cos1 = k_.gravity * k_.gravity_link1 * trig.cos_alpha + g_cos2;
    const Scalar dm11_dbeta = -k_.m11_cos * trig.sin_beta;
    StateJacobian jacobian = StateJacobian::Zero();
    jacobian(0, 2) = Scalar(1);
    jacobian(2, 0) = g_cos1 / m11;
    jacobian(2, 1) = (g_cos2 - dm11_dbeta * r1 / m11) / m11;
    jacobian(2, 2) = -joint1_friction_derivative(x(2)) / m11;
    return jacobian;
  }

  // Filippov decision on dbeta = 0: stick while the friction can hold the joint.
  int mode_on_stick_manifold(const State& x, const Input& u) const noexcept {
    using std::abs;
    const Scalar lambda = stick_friction_torque(x, u);
    if (abs(lambda) <= stick_limit()) return kStick;
    return lambda > Scalar(0) ? kSlipPositive : kSlipNegative;
  }

  TwoLinkManipulatorParams params_;
  Coefficients k_;
};

}  // namespace pinnpid
