// Two coupled tanks in cascade, the upper one fed by a pump and draining into the lower one
// through a bottom outlet (Torricelli): this project's fourth built-in plant ("two-tank").
//
//   state x = [h_l, h_u]   lower and upper level [cm]: the controlled lower level first, because
//                          AdaptivePid's per-coordinate PID drives state coordinate i with
//                          input i (adaptive_pid_settings.hpp, GainStructure::kPerCoordinate)
//   input u = [v]          pump voltage [V], box [0, 4] (a pump only pushes: one-sided)
//
//   A_u h_u' = k max(0, v - v_dz) - a_u s(2 g h_u)
//   A_l h_l' = a_u s(2 g h_u) - (a_l + a_leak) s(2 g h_l) + q_d
//
// with s(y) the regularised square root below (s(y) = sqrt(y) away from 0). Units cm, s.
//
// Parameter source: K. H. Johansson, "The quadruple-tank process: a multivariable laboratory
// process with an adjustable zero", IEEE Trans. Control Systems Technology 8(3):456-465, 2000,
// Table I (A_1 = A_3 = 28 cm^2, a_1 = a_3 = 0.071 cm^2, g = 981 cm/s^2) and Table II (pump gain
// k_2 = 3.35 cm^3/(V s), the minimum-phase operating point P-): its tank 3 (upper here) drains
// into its tank 1 (lower here), fed by pump 2 with gamma_2 = 0 (all of pump 2's flow into tank 3;
// pump 1 off). Its level sensors (k_c = 0.50 V/cm) are left out: the levels are measured in cm.
//   - steady level of either tank at constant v: h = (k v / a)^2 / (2 g) = 1.135 v^2 cm (both
//     tanks alike: the lower one carries the upper one's flow through the same outlet area);
//   - linearised at h = 10 cm (v = 2.97 V): each tank a lag T = (A / a) sqrt(2 h / g) = 56.3 s,
//     gain v -> h_u k T / A = 6.74 cm/V, h_u -> h_l 1 (equal tanks), so v -> h_l is
//     6.74 / (56.3 s + 1)^2.
//
// The square root's slope is infinite at h = 0, so f would have no Jacobian there (and an
// emptying tank is reached in finite time: CVODE's Newton iteration and the PINN's physics loss
// both need a finite dfdx on the whole state box). s(y) is therefore evaluated through the
// level as sqrt(2 g) r(h), r(h) = h / (h^2 + eps^2)^(1/4):
//   - r(h) = sqrt(h) (1 + eps^2 / h^2)^(-1/4): relative error eps^2 / (4 h^2) for h >> eps, with
//     eps = 0.05 cm 6e-6 at 10 cm, 1e-4 at 2.5 cm, 6 % at 0.1 cm;
//   - r'(h) = (h^2 / 2 + eps^2) / (h^2 + eps^2)^(5/4): at most 1 / sqrt(eps) = 4.5 cm^-1/2 at
//     h = 0 (28 x sqrt's slope at 10 cm), so an empty tank's outflow is linear in h with rate
//     a sqrt(2 g) / (A sqrt(eps)) = 0.50 /s: not stiff (PlantFlow's RK4 step dT / 50 = 0.1 s
//     has h |lambda| = 0.05);
//   - r is odd: a level slightly below 0 (a CVODE overshoot of an emptying tank) gives a
//     small negative outflow, i.e. the level returns to 0 instead of the root being undefined.
//     No clip, so f stays smooth.
// The pump's dead zone max(0, v - v_dz) is a kink in u only, which is held over each interval:
// f stays smooth in x, and dfdu takes the right derivative at v = v_dz (k: the direction into
// the box from its lower bound v = 0 = v_dz, so that an optimiser at the bound sees the pump).
//
// State box [0, 20] cm x [0, 20] cm: invariant under every admissible input with the nominal
// parameters (q_d = 0, no leak): at v_max = 4 V the steady level is 18.16 cm < 20, and at 20 cm
// the upper tank's outflow a sqrt(2 g 20) = 14.06 cm^3/s exceeds the pump's 13.4; the lower
// tank's outflow at 20 cm exceeds its inflow whenever h_u <= 20. A positive inflow disturbance
// q_d lifts the lower tank's steady level at full pump past the box (q_d = 3 cm^3/s: 27 cm),
// so a scenario that adds q_d must keep the pump below full.
//
// Header-only and allocation-free like the other plants (float or double).
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "pinnpid/plants/box.hpp"

namespace pinnpid {

struct TwoTankParams {
  double upper_area = 28.0;            // A_u [cm^2] (Johansson's A_3)
  double lower_area = 28.0;            // A_l [cm^2] (A_1)
  double upper_outlet_area = 0.071;    // a_u [cm^2] (a_3)
  double lower_outlet_area = 0.071;    // a_l [cm^2] (a_1)
  double pump_gain = 3.35;             // k [cm^3 / (V s)] (k_2 at P-)
  double gravity = 981.0;              // g [cm / s^2]
  double pump_dead_zone = 0.0;         // v_dz [V]: no flow below it
  double leak_area = 0.0;              // a_leak [cm^2]: a second outlet of the lower tank
  double inflow_disturbance = 0.0;     // q_d [cm^3 / s] into the lower tank
  double regularization_level = 0.05;  // eps [cm] of the square root near an empty tank

  // Every parameter under a stable snake_case name (plants/named_parameters.hpp).
  template <class Self, class Fn>
  static void for_each(Self& self, Fn&& fn) {
    fn("upper_area", self.upper_area);
    fn("lower_area", self.lower_area);
    fn("upper_outlet_area", self.upper_outlet_area);
    fn("lower_outlet_area", self.lower_outlet_area);
    fn("pump_gain", self.pump_gain);
    fn("gravity", self.gravity);
    fn("pump_dead_zone", self.pump_dead_zone);
    fn("leak_area", self.leak_area);
    fn("inflow_disturbance", self.inflow_disturbance);
    fn("regularization_level", self.regularization_level);
  }
};

template <typename Scalar_ = double>
class TwoTank {
 public:
  using Scalar = Scalar_;
  static constexpr int kStateSize = 2;
  static constexpr int kInputSize = 1;
  using State = Eigen::Matrix<Scalar, kStateSize, 1>;
  using Input = Eigen::Matrix<Scalar, kInputSize, 1>;
  using StateJacobian = Eigen::Matrix<Scalar, kStateSize, kStateSize>;
  using InputJacobian = Eigen::Matrix<Scalar, kStateSize, kInputSize>;
  using Params = TwoTankParams;

  explicit TwoTank(const TwoTankParams& params = {})
      : params_(params),
        inv_au_(Scalar(1.0 / params.upper_area)),
        inv_al_(Scalar(1.0 / params.lower_area)),
        cu_(Scalar(params.upper_outlet_area * std::sqrt(2.0 * params.gravity))),
        cl_(Scalar((params.lower_outlet_area + params.leak_area) * std::sqrt(2.0 * params.gravity))),
        k_(Scalar(params.pump_gain)),
        vdz_(Scalar(params.pump_dead_zone)),
        qd_(Scalar(params.inflow_disturbance)),
        eps2_(Scalar(params.regularization_level * params.regularization_level)) {}

  const TwoTankParams& params() const noexcept { return params_; }

  static constexpr const char* name() noexcept { return "two-tank"; }

  // Levels 0..20 cm (invariant, see the header comment); the pump 0..4 V.
  static Box<Scalar, kStateSize> state_box() { return {State::Zero(), State::Constant(Scalar(20))}; }
  static Box<Scalar, kInputSize> input_box() { return {Input::Zero(), Input::Constant(Scalar(4))}; }

  // r(h) = h / (h^2 + eps^2)^(1/4), the regularised sqrt(h), and its slope.
  Scalar root(Scalar h) const noexcept {
    using std::sqrt;
    return h / sqrt(sqrt(h * h + eps2_));
  }
  Scalar root_slope(Scalar h) const noexcept {
    using std::sqrt;
    const Scalar s = h * h + eps2_;
    const Scalar quarter = sqrt(sqrt(s));  // s^(1/4)
    return (Scalar(0.5) * h * h + eps2_) / (s * quarter);
  }

  // Pump flow k max(0, v - v_dz) [cm^3/s] and the outflows [cm^3/s] of the upper tank and of
  // the lower one (outlet and leak together).
  Scalar pump_flow(Scalar v) const noexcept { return v > vdz_ ? k_ * (v - vdz_) : Scalar(0); }
  Scalar upper_outflow(Scalar hu) const noexcept { return cu_ * root(hu); }
  Scalar lower_outflow(Scalar hl) const noexcept { return cl_ * root(hl); }

  State f(const State& x, const Input& u) const noexcept {
    const Scalar qu = upper_outflow(x(1));
    State dx;
    dx << inv_al_ * (qu - lower_outflow(x(0)) + qd_), inv_au_ * (pump_flow(u(0)) - qu);
    return dx;
  }

  StateJacobian dfdx(const State& x, const Input& /*u*/) const noexcept {
    const Scalar du = cu_ * root_slope(x(1));
    StateJacobian j;
    j << -inv_al_ * cl_ * root_slope(x(0)), inv_al_ * du, Scalar(0), -inv_au_ * du;
    return j;
  }

  InputJacobian dfdu(const State& /*x*/, const Input& u) const noexcept {
    InputJacobian j;
    j << Scalar(0), (u(0) >= vdz_ ? inv_au_ * k_ : Scalar(0));
    return j;
  }

  // Stored water volume A_l h_l + A_u h_u [cm^3] (its rate is the pump flow plus q_d minus the
  // lower tank's outflow: the mass balance the tests check CVODE against).
  Scalar volume(const State& x) const noexcept {
    return Scalar(params_.lower_area) * x(0) + Scalar(params_.upper_area) * x(1);
  }

  // The steady levels [h_l, h_u] at a constant pump voltage: h_u where the upper outflow equals
  // the pump flow, h_l where the lower outflows equal that flow plus q_d (0 where it is not
  // positive).
  // Exact for the regularised root: c r(h) = q, with H = (q / c)^2 the unregularised level,
  // gives h^4 = H^2 (h^2 + eps^2), so h^2 = (H^2 + H sqrt(H^2 + 4 eps^2)) / 2, h ~ H + eps^2 / (2 H).
  State steady_state(Scalar v) const noexcept {
    const Scalar q = pump_flow(v);
    State x;
    const Scalar yu = q / cu_, yl = (q + qd_) / cl_;
    x << steady_level(yl > Scalar(0) ? yl * yl : Scalar(0)), steady_level(yu > Scalar(0) ? yu * yu : Scalar(0));
    return x;
  }

 private:
  Scalar steady_level(Scalar level) const noexcept {
    using std::sqrt;
    return sqrt(Scalar(0.5) * (level * level + level * sqrt(level * level + Scalar(4) * eps2_)));
  }

  TwoTankParams params_;
  Scalar inv_au_, inv_al_, cu_, cl_, k_, vdz_, qd_, eps2_;
};

}  // namespace pinnpid
