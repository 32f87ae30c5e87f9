// Two coupled tanks (pinnpid/plants/two_tank.hpp): its registration. The PID acts on the lower
// level through the pump voltage.
#pragma once

#include <cmath>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "pinnpid/gain_constraint.hpp"
#include "pinnpid/plants/two_tank.hpp"
#include "plant_registration.hpp"

namespace pinnpid::scenarios {

template <>
struct PlantRegistration<TwoTank<double>> {
  using Plant = TwoTank<double>;
  static constexpr int kHiddenWidth = 32;  // 4 -> 32x3 -> 2
  static constexpr int kHiddenLayers = 3;
  // dT = 5 s. Each tank is a lag of 56 s at 10 cm (slower at higher levels: T ~ sqrt(h)), and a
  // robust loop closes at tau_c ~ 30 s (below), so 5 s samples the closed-loop time constant 6
  // times and its crossover (~0.03 rad/s) 20 x below the sampled loop's Nyquist limit pi / dT =
  // 0.63 rad/s; the ZOH's delay dT / 2 = 2.5 s is small against the lags. The horizon of 20
  // intervals spans 100 s, about 3 tau_c: a shorter dT (2 s, 40 s) would let the adaptive PID
  // and the MPCs see less than one lag of the consequences of their inputs. A PINN interval
  // moves a level by at most 2.4 cm (full pump into an empty upper tank, 0.48 cm/s).
  static constexpr double kDt = 5.0;
  static constexpr const char* kClassName = "TwoTank";  // in the Python module
  static constexpr const char* kSummary =
      "Two coupled tanks in cascade (Johansson 2000, tanks 3 and 1), Torricelli outflows, pump voltage "
      "input; state [h_l, h_u] (cm, the controlled lower level first), input [v] (V).";

  static std::vector<std::string> state_names() { return {"h_l", "h_u"}; }
  static std::vector<std::string> input_names() { return {"v"}; }
  // The lower level: coordinate 0, because AdaptivePid's per-coordinate PID drives state
  // coordinate i with input i (whatever controlled() says; the metrics read controlled()).
  static std::vector<int> controlled() { return {0}; }
  static std::vector<std::string> gain_names() { return {"Kp", "Ki", "Kd"}; }

  // The payload fault of a process plant: a larger lower tank (its cross-section A_l times the
  // factor), i.e. a slower controlled level with the same steady state.
  static Plant with_payload(double factor) {
    TwoTankParams p;
    p.lower_area *= factor;
    return Plant(p);
  }
  static std::vector<std::pair<std::string, TwoTankParams>> presets() { return {}; }
  // Second order in v -> h_l, but nonlinear (square-root outflows) and not of the M s^2 + D s
  // + K form with the input's scale: no Routh-Hurwitz barrier.
  static NoGainConstraint stability_constraint() { return {}; }
  static std::optional<SecondOrderPlant> second_order() { return std::nullopt; }

  // The practitioner's fixed PID: SIMC (Skogestad 2003) on the linearisation at h_u = h_l =
  // 10 cm (v = 2.97 V), v -> h_l:
  //   G(s) = k e^(-theta s) / ((tau1 s + 1)(tau2 s + 1)),  k = 6.74 cm/V,
  //   tau1 = tau2 = (A / a) sqrt(2 h / g) = 56.3 s, theta = dT / 2 = 2.5 s (the ZOH).
  //   SIMC for a second-order process (series PID): Kc = tau1 / (k (tau_c + theta)),
  //   tau_I = min(tau1, 4 (tau_c + theta)), tau_D = tau2.
  //   tau_c = 30 s (about tau1 / 2), not SIMC's tight tau_c = theta = 2.5 s: the gain and the lags
  //   move with the level (6.0 cm/V and 50 s at 8 cm, 8.0 cm/V and 67 s at 14 cm: the steps'
  //   range), and the derivative acts on 1 % level noise (0.1 cm at 10 cm), which puts
  //   Kd sqrt(2) 0.1 cm / dT = 0.41 V rms on the pump at tau_c = 30 s and 2.7 V at tau_c = theta;
  //   the closed loop is still twice as fast as the open loop.
  //   Kc = 56.3 / (6.74 * 32.5) = 0.257 V/cm, tau_I = min(56.3, 130) = 56.3 s, tau_D = 56.3 s; in
  //   parallel form Kp = Kc (1 + tau_D / tau_I) = 0.514, Ki = Kc / tau_I = 0.00457, Kd = Kc tau_D
  //   = 14.5, rounded to (0.5, 0.0045, 15).
  // The fixed PID starts, like every PID of the runner, with an empty integral: from a steady
  // state its output is the P and D terms only, so its first segment carries the integral's
  // start-up (Ki e_int must reach the steady pump voltage, ~3 V) as well as the step.
  static FixedPidGrid fixed_pid_grid() {
    return {{0.2, 0.3, 0.5, 0.8, 1.2, 2.0, 3.0, 5.0},
            {0.0, 0.002, 0.0045, 0.008, 0.015, 0.03, 0.06, 0.1},
            {0.0, 5.0, 10.0, 15.0, 25.0, 40.0}};
  }

  // The metrics' windows are in seconds (compute_metrics); at dT = 5 s a segment's "late
  // error" (its last 5 s) is |e| at its last sample (and at the end state, for the last
  // segment), its "steady-state error" (last 2 s) has no sample but the end state's (NaN for
  // the other segments), "max error after 2 s" and "after 5 s" both start at the first sample
  // after the step, and the settling time is resolved to 5 s.
  // Sensor noise 1 % (multiplicative, as in every scenario): 0.1 cm at 10 cm. R = 1e-3 on the
  // pump: the steady input is not zero (2.97 V at 10 cm), and R u^2 with u^2 = h / 1.135 moves
  // an optimum's steady level down by about R / (2.27 Q) = 4e-4 cm (Q = 1 on h_l).
  static std::vector<Scenario> scenarios() {
    Scenario base;
    base.plant = Plant::name();
    base.dt = kDt;
    base.controlled = controlled();
    base.state_weight = vector_of({1.0, 0.0});  // the lower level alone (h_u = h_l holds only without q_d)
    base.input_weight = vector_of({1e-3});
    base.input_lower = vector_of({0.0});
    base.input_upper = vector_of({4.0});
    base.gain_lower = vector_of({0, 0, 0});
    // The gain box holds SIMC's tight tuning (tau_c = theta: 3.3, 0.030, 94) in Kp and Ki, and
    // 3.5 x the robust tuning's Kd.
    base.gain_upper = vector_of({5.0, 0.1, 50.0});
    base.gain_names = gain_names();
    base.horizon = 20;
    // The `offset-free` preset keeps the 20 (100 s): its 10 elsewhere would be 50 s, less than one
    // tank's lag. At 100 deterministic iterations per step two-tank-levels' IAE is 0.978 x the
    // tuned PID's against 1.033 x with 10, and under 1 on all 8 noise seeds against 3 of 8
    // (tools/seed_spread.py); two-tank-disturbance's 0.872 x against 0.956 x (docs/results.md).
    base.offset_free_horizon = 20;
    // Iterations per step: 300, a few ms (the default budget, 10 % of dT, would be 0.5 s).
    base.max_iterations = 300;
    base.fixed_gains = vector_of({0.5, 0.0045, 15.0});  // SIMC, above
    base.noise = 0.01;

    Scenario levels = base;
    levels.name = "two-tank-levels";
    levels.duration = 1000.0;
    levels.x0 = vector_of({10.0, 10.0});  // the steady state at 10 cm (equal tanks: h_u = h_l)
    levels.reference = {{0.0, vector_of({14.0, 14.0})}, {400.0, vector_of({8.0, 8.0})}, {700.0, vector_of({12.0, 12.0})}};
    levels.description = "two tanks from the steady state at 10 cm, h_l_ref 14 / 8 / 12 cm at 0 / 400 / 700 s, 1 % "
                         "multiplicative sensor noise, 1000 s";
    // tools/tune_fixed_pid.py: IAE 789.2, 0.503 x the SIMC PID (1569.4).
    levels.tuned_gains = vector_of({2.0, 0.06, 25.0});
    levels.tuned_on = levels.name;

    Scenario disturbance = base;
    disturbance.name = "two-tank-disturbance";
    disturbance.duration = 800.0;
    disturbance.x0 = vector_of({8.0, 8.0});
    // The same target twice: the second entry splits the metrics at the disturbance (segment 2:
    // its peak error max_error_after_5s and its late error; no settling time for a step of size 0).
    disturbance.reference = {{0.0, vector_of({10.0, 10.0})}, {400.0, vector_of({10.0, 10.0})}};
    disturbance.plant_changes = {{400.0, {{"inflow_disturbance", 3.0}}}};
    disturbance.description = "two tanks from the steady state at 8 cm to h_l_ref 10 cm, +3 cm^3/s inflow into the lower "
                              "tank from 400 s, 1 % multiplicative sensor noise, 800 s";
    // tools/tune_fixed_pid.py: IAE 165.0, 0.192 x the SIMC PID (860.7).
    disturbance.tuned_gains = vector_of({2.0, 0.06, 15.0});
    disturbance.tuned_on = disturbance.name;
    return {levels, disturbance};
  }

  // A 1000 s self-loop from [h_l, h_u] = [7.5, 7.5] cm under v_k = 2.6 + 0.8 sin(0.013 t_k) + 0.5 cos(0.031
  // t_k), t_k = k dT (1.3..3.9 V: steady levels 1.9..17.3 cm, periods 480 s and 200 s, i.e. the
  // closed loop's band; stays inside the state box).
  static ValidationTrajectory validation_trajectory() {
    ValidationTrajectory v{"two_tank_test_trajectory", vector_of({7.5, 7.5}), Eigen::MatrixXd(200, 1)};
    for (int k = 0; k < 200; ++k) {
      const double t = k * kDt;
      v.inputs(k, 0) = 2.6 + 0.8 * std::sin(0.013 * t) + 0.5 * std::cos(0.031 * t);
    }
    return v;
  }
};

}  // namespace pinnpid::scenarios
