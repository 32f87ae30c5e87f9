// Closed-loop runs of a Scenario: a controller (adaptive, fixed, pinn-mpc, nominal-mpc) against
// the CVODE plant, the controller seeing the (optionally noisy) measured state; the trajectory
// and the metrics of the README.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "scenario.hpp"

namespace pinnpid::scenarios {

// An injected fault: `kind` from `start` [s] for `steps` control steps.
//   dropout        the measurement is NaN
//   stuck          the measurement stays at its value at `start`
//   spikes         additive sensor noise, sigma 10 x the scenario's relative noise (x 1 % where
//                  it has none) of the half-width of the plant's state box
//   actuator-half  the plant receives the input clipped to half the input box
//   payload        the plant changes at `start` for good: its registration's with_payload(1.2)
//                  (manipulator: link-2 payload +20 %; MSD: mass +20 %), made from the
//                  registration's default parameters (not from RunOptions::plant_parameters;
//                  RunOptions::plant_changes sets any parameters instead)
//   budget-cut     the controller's per-step budget is cut to 10 % (deterministic: its iteration cap)
struct Fault {
  std::string kind;
  double start = 0.0;
  int steps = 1;
};

// Parses "KIND@START+STEPS" (e.g. "dropout@10+3"); throws std::invalid_argument.
Fault parse_fault(const std::string& text);

// Parses "NAME=VALUE[,NAME=VALUE...]" (e.g. "load_inertia=0.065,coulomb_torque=0"): named plant
// parameters; throws std::invalid_argument. Whether the names exist is checked against the
// plant when a run starts.
std::vector<std::pair<std::string, double>> parse_plant_parameters(const std::string& text);
// Parses "TIME:NAME=VALUE[,NAME=VALUE...]" (e.g. "20:load_inertia=0.065"); throws std::invalid_argument.
PlantChange parse_plant_change(const std::string& text);

struct RunOptions {
  std::string controller = "adaptive";  // adaptive | fixed | tuned | pinn-mpc | nominal-mpc
  // Applies to the adaptive controller only. "offset-free" (the default: it meets more of the
  // control-quality bars than "paper" at 20 ms and at 2 ms, docs/results.md) fills what is not
  // given with the formulation of issue 15: input-rate S = 3000 R (30 on the manipulator and
  // the MSD), mu = dT/2 x the mean of R (1e-3 on the manipulator and the MSD), a horizon of 10
  // steps, the barrier's ramp ending at rho = 0.1, and the state estimator chosen by the
  // declared sensor noise: none -> state gain 1 with the model bias (0.3), which removes the
  // model's own bias; noisy -> state gain 0.05, which averages the noise through the model,
  // with the model bias (0.05) learnt from consecutive measurements (an output disturbance
  // cannot stand for an inflow into a tank, which integrates it); out of the model's domain
  // the fixed PID's gains (fallback_gains). "paper": the paper's (P6) with this project's
  // per-step gains and mu = 0.01, nothing filled in (the reproduction tables).
  std::string preset = "offset-free";
  std::string model_path;               // empty: models/<plant>.pinn of the source tree
  Eigen::VectorXd x0;                   // empty: the scenario's
  double budget_us = -1.0;              // per-step budget; < 0: 10 % of dt
  int max_iterations = -1;              // < 0: the scenario's
  double noise = -1.0;                  // < 0: the scenario's
  std::uint64_t seed = 1;
  bool deterministic = false;           // adaptive: fixed iteration count, no clock
  // The scalar type of the PID controller's model, rollout and optimiser (adaptive, fixed and
  // tuned): "double" or "float". A float iteration is cheaper (pinnpid-bench compares them), so
  // a time budget holds more iterations. Float needs the plant's committed architecture (the
  // compiled fixed-size network). The plant, the runner and the metrics stay double.
  std::string scalar = "double";
  // Adaptive-controller variants (the options of AdaptivePidSettings), by name.
  std::string gain_schedule = "per-step";      // held | per-step | one-step-ahead
  std::string derivative = "error-difference";  // error-difference | velocity-error
  std::string quadrature = "trapezoid";        // trapezoid | simpson
  int horizon = -1;                             // < 0: the preset's (offset-free: 10), else the scenario's
  double regularization = -1.0;                 // mu of Theta; < 0: the preset's, else the scenario's
  // The scale of each gain in Theta (AdaptivePidSettings::gain_regularization_scale): "one",
  // the paper's ||F - F_c||^2, or "box", the largest magnitude the gain box allows that gain
  // (max(|lower|, |upper|)), so that mu weighs each gain by its share of that whatever its
  // units (the dc-motor's Kp up to 30 V/rad beside its Kd up to 5 V s/rad).
  std::string mu_scale = "one";
  // The terms beyond the paper (AdaptivePidSettings): S on every input, the centre of Theta
  // (zero | initial | last | fixed | tuned: initial gains = the scenario's fixed or tuned PID
  // gains), the
  // smoothness weight across the per-step gain schedule.
  double input_rate_weight = 0.0;
  // S as a multiple of each input's weight R (S = value * R, per input) where
  // input_rate_weight is 0. Both terms are in the units of the squared input, so the ratio
  // carries over between plants whose R was set for their own input scale; an absolute S does
  // not (S = 30 is 3000 R on the manipulator, 300000 R on the dc-motor's volts). 0: none.
  double relative_input_rate = 0.0;
  std::string gain_centre = "zero";
  double gain_smoothness = 0.0;
  double learning_rate = -1.0;  // Adam's; <= 0: AdamSettings' default (the paper's 1e-2)
  // The gains' optimiser (AdaptivePidSettings::optimiser): "adam" (the paper's) or "lbfgs"
  // (projected L-BFGS, its curvature carried from step to step).
  std::string optimiser = "adam";
  // Adam's moment estimates carried from one step to the next with the warm-started gains
  // (AdamSettings::reset_moments_each_step = false); the paper resets them every step.
  bool carry_adam_moments = false;
  // T_f of the derivative filter [s] (AdaptivePidSettings::derivative_filter_time); 0: none.
  double derivative_filter = 0.0;
  // The ISA setpoint weights b (proportional) and c (error-difference derivative) on the
  // controlled coordinates (AdaptivePidSettings::setpoint_weight, derivative_setpoint_weight);
  // 1, 1: the paper's law; c = 0 takes the derivative of the measurement alone (no kick at a
  // reference step).
  double setpoint_weight = 1.0;
  double derivative_setpoint_weight = 1.0;
  // The rest of the PID block (AdaptivePidSettings), for adaptive, fixed and tuned alike:
  // anti-windup "conditional" (integration) or "back-calculation" with the tracking time
  // constant T_t [s] (<= 0: the settings' default); a hard limit on |u_k - u_{k-1}| per interval
  // on every input (<= 0: none); an error deadband on the controlled coordinates (0: none).
  std::string anti_windup = "conditional";
  // What the integral action integrates (AdaptivePidSettings::integral_form): "error" (the
  // paper's Ki e_int) or "gain-weighted" (the integral of Ki e).
  std::string integral_form = "error";
  double tracking_time_constant = 0.0;
  double input_rate_limit = 0.0;
  double error_deadband = 0.0;
  // The pseudo-Huber width of the cost's error term (AdaptivePidSettings::error_penalty_width)
  // on the controlled coordinates, as a fraction of each one's state-box half-width (so that
  // one value carries over between plants); 0: the quadratic e'Q e; unset: the preset's
  // (offset-free: 0.03; paper: 0).
  std::optional<double> error_penalty_width;
  // Q and Q_T of (P6) as a multiple of the scenario's Q; unset: the preset's (offset-free:
  // 1 / (2 x error_penalty_width), so that an error beyond the width costs q h |e| with h the
  // box half-width; paper: 1). The MPC baselines keep the scenario's Q.
  std::optional<double> error_weight;
  // Q_T, the terminal error weight of (P6), as a multiple of the scenario's Q (the stage
  // weight); 1: Q_T = Q, the paper's (negative or NaN: refused by the controller). The MPC
  // baselines keep Q_T = Q.
  double terminal_weight = 1.0;
  // R, the input weight of (P6), as a multiple of the scenario's R; 1: the scenario's. The
  // input-rate S = relative_input_rate x R stays relative to the scenario's R, so that this
  // changes the u'R u term alone. The MPC baselines keep the scenario's R.
  double input_weight = 1.0;
  // The adaptive controller's gains where the measurement leaves the model's domain
  // (AdaptivePidSettings::fallback_gains): "fixed", the fixed PID's (the scenario's, or
  // --gains), switched to bumplessly; "held", the model's last good gains (the paper's, which
  // one poor model's negative Ki ran away with: docs/mismatch.md); empty: the preset's
  // (offset-free: fixed; paper: held).
  std::string fallback_gains;
  // The gains of the "fixed" controller (and the centre of --gain-centre fixed); empty: the
  // scenario's fixed_gains.
  Eigen::VectorXd gains;
  // The barrier's rho ramp (BarrierSettings) where the scenario has a gain constraint; <= 0:
  // the preset's (offset-free: rho_end 0.1), else the settings' default (the paper's 1e4 -> 1e-3).
  double barrier_rho_start = 0.0;
  double barrier_rho_end = 0.0;
  // Whether the controller sees the future reference over its horizon (preview) or only the
  // current one, held (a PID without knowledge of the schedule).
  bool preview = false;
  // The adaptive controller's state estimator (StateEstimatorSettings): state gain L on every
  // coordinate, disturbance gain on the controlled ones, model bias gain on every coordinate.
  // L < 0: off (the raw measurement).
  double estimator_state_gain = -1.0;
  double estimator_disturbance_gain = 0.0;
  double estimator_model_bias_gain = 0.0;
  // The bias's change detector on the controlled coordinates (StateEstimatorSettings::
  // model_bias_fast_gain; 0: off).
  double estimator_model_bias_fast_gain = 0.0;
  double estimator_model_bias_jump = 0.0;  // its band in RMS units; 0: the settings' default
  // Its jump only where the measurement monitor flags the coordinate (StateEstimatorSettings::
  // model_bias_jump_needs_flag); not given: the preset's (offset-free: on with sensor noise).
  std::optional<bool> estimator_bias_jump_needs_flag;
  // What a jump of the bias restarts (StateEstimatorSettings): "none", "mean" (the bias is the
  // running mean of the samples since: model_bias_running_mean), "estimate" (the estimate
  // restarts at the measurement: estimate_restart) or "both".
  std::string estimator_bias_restart = "none";
  // The bias learns from consecutive measurements (StateEstimatorSettings::
  // model_bias_from_measurements) instead of the filtered innovation.
  bool estimator_bias_from_measurements = false;
  // Its samples clipped to the measurement monitor's limit (StateEstimatorSettings::
  // model_bias_clipped); not given: the preset's (offset-free: on without sensor noise).
  std::optional<bool> estimator_bias_clipped;
  // The estimator acts on the measurement while the monitor flags more than this share of the
  // steps (StateEstimatorSettings::model_distrust_share; 0: off).
  double estimator_model_distrust_share = 0.0;
  std::vector<Fault> faults;
  // The simulated ("real") plant: its registration's default parameters with these set by name
  // (a plant that differs from the nominal model a PINN was trained on). nominal-mpc, the
  // exact-model MPC, predicts with the same parameters. Empty: the defaults.
  std::vector<std::pair<std::string, double>> plant_parameters;
  // Changes of the simulated plant during the run besides the scenario's own (at equal times
  // after them): the online mismatch. No controller is told, nominal-mpc included.
  std::vector<PlantChange> plant_changes;
  // > 0: each step starts on the next boundary of this wall-clock period (PeriodicWake), as in
  // a real-time loop, instead of back to back.
  double period_us = 0.0;
};

struct TrajectoryRow {
  double t = 0.0;
  Eigen::VectorXd x, reference, input, gains;
  // What the controller was given (sensor noise and faults included), the state it acted on
  // (AdaptivePid's estimate, the measurement where its estimator is off, as for the fixed and
  // tuned PIDs; the measurement for the MPCs) and AdaptivePid's model bias (NaN for the MPCs);
  // not in the CSV. NaN in the end row.
  Eigen::VectorXd measured, estimate, model_bias;
  double cost = 0.0;
  int iterations = 0;
  double compute_us = 0.0;  // step() wall time as the controller measured it (its budget clock)
  double cpu_us = 0.0;      // thread CPU time of the step, measured by the runner (not in the CSV)
  std::string status;
};

struct CoordinateMetrics {
  int index = 0;
  std::vector<double> step_times;        // start of each reference segment
  std::vector<double> settling_time;     // per segment, from its start; NaN: not settled
  std::vector<double> overshoot;         // per segment, as a fraction of the step size
  std::vector<double> steady_state_error;  // per segment: mean |e| over its last 2 s
  std::vector<double> max_error_after_2s;  // per segment: max |e| from 2 s after its start
  std::vector<double> max_error_after_5s;  // per segment: max |e| from 5 s after its start
  std::vector<double> late_error;          // per segment: mean |e| over its last 5 s
  double iae = 0.0;
  double ise = 0.0;
};

// A fault against the same run without it (same seed; use deterministic mode, or the timing
// noise of two runs is measured too): the excess tracking error of the controlled coordinates,
// |e_fault| - |e_nominal|, at each step.
struct FaultMetrics {
  Fault fault;
  double end = 0.0;                // when the fault stops [s] (payload: the run's end)
  double max_error_during = 0.0;   // max excess error from the fault's start to the recovery window's end
  double band = 0.0;               // recovery band on the excess error: 0.02 (rad or m)
  double recovery_s = 0.0;         // from `end` (payload: its start) until the excess stays within
                                   // the band up to the next reference change; NaN: never
  int flagged_steps = 0;           // steps in the fault window whose status is not normal
  std::map<std::string, int> statuses;  // statuses seen in the fault window
  bool inputs_admissible = true;   // every input finite and inside the input box
};

struct RunMetrics {
  std::vector<CoordinateMetrics> coordinates;
  std::map<std::string, double> status_share;
  // Per input: sum_k |u_{k+1} - u_k| over the run (how much the actuator is moved).
  std::vector<double> input_total_variation;
  double compute_median_us = 0.0, compute_p99_us = 0.0, compute_max_us = 0.0;
  // Thread CPU time per step: the wall time less the time the thread was descheduled (and
  // the time the host preempted the virtual CPU, where the guest accounts steal time: this
  // project's VM does not).
  double compute_cpu_median_us = 0.0, compute_cpu_p99_us = 0.0, compute_cpu_max_us = 0.0;
  // MSD only: the frozen-gain loop L_k(s) = (Kp + Ki/s + Kd s) / (M s^2 + D s + K) per step.
  std::vector<double> margin_t, stability_margin, crossover_rad_s;
  double mean_crossover_rad_s = 0.0;
  double min_stability_margin = 0.0;
  std::vector<FaultMetrics> faults;
};

struct RunResult {
  std::string scenario, controller, plant;
  std::vector<std::string> state_names;  // the plant registration's
  double dt = 0.0;
  std::vector<int> controlled;
  std::vector<std::string> gain_names;
  std::vector<TrajectoryRow> rows;  // one per control step, plus the end state
  RunMetrics metrics;
  double wall_s = 0.0;
  std::map<std::string, std::string> settings;  // what was run, for the report
};

RunResult run_scenario(const Scenario& scenario, const RunOptions& options);

// The estimator's gains (L, LD), (L, LD, LW) or (L, LD, LW, LF), each in [0, 1], into `options`
// (pinnpid-sim --estimator, run_scenario's estimator=); throws std::invalid_argument naming
// `what` otherwise.
void set_estimator_gains(RunOptions& options, const std::vector<double>& gains, const std::string& what);

// The run's metrics. The first segment's step (its 2 % settling band, its overshoot) is taken
// from the run's initial state, rows.front().x, which differs from scenario.x0 for a run from
// another initial state (RunOptions::x0).
RunMetrics compute_metrics(const Scenario& scenario, const std::vector<TrajectoryRow>& rows);

// The q-quantile (0..1) of `values` as the metrics take it: the sorted value at floor(q (n - 1));
// NaN for none.
double percentile(std::vector<double> values, double q);

// The frozen-gain analysis of one gain vector [Kp, Ki, Kd] on M s^2 + D s + K.
struct FrozenLoop {
  double stability_margin;  // signed distance of the Nyquist curve to -1 (negative: unstable)
  double crossover_rad_s;   // |L(j w)| = 1 (the largest such w); NaN if none
};
FrozenLoop analyse_frozen_loop(double kp, double ki, double kd, double mass, double damping, double stiffness);

void write_trajectory_csv(const RunResult& result, const std::string& path);
std::string metrics_json(const RunResult& result);
// The shortest text that reads back to the same double ("nan", "inf"), as the CSV and the JSON
// write numbers (report.cpp).
std::string number_text(double v);

}  // namespace pinnpid::scenarios
