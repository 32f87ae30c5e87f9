#include "closed_loop.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include <time.h>

#include "builtin_plants.hpp"
#if PINNPID_HAS_MPC_BASELINES
#include "input_sequence_mpc.hpp"
#endif
#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/capacity_mlp.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"
#include "pinnpid/plants/named_parameters.hpp"
#include "pinnpid/plants/plant_flow.hpp"
#include "pinnpid/realtime.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"

#ifndef PINNPID_SOURCE_DIR
#define PINNPID_SOURCE_DIR "."
#endif

namespace pinnpid::scenarios {

namespace {

// A weight file with another architecture than its plant's committed model runs on the
// runtime-sized model.
using RuntimeNet = CapacityMlp<double>;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct ControllerOutput {
  Eigen::VectorXd input, gains;
  Eigen::VectorXd estimate, model_bias;  // AdaptivePid's (fixed and tuned too); empty for the MPCs
  double cost = kNaN;
  int iterations = 0;
  double compute_us = 0.0;
  std::string status = "-";
};

class LoopController {
 public:
  virtual ~LoopController() = default;
  virtual ControllerOutput step(const Eigen::VectorXd& measured, const Eigen::MatrixXd& window) = 0;
  virtual void freeze() {}
  virtual void set_budget_us(double) {}
  virtual void set_max_iterations(int) {}
};

GainSchedule parse_schedule(const std::string& name) {
  if (name == "held") return GainSchedule::kHeld;
  if (name == "per-step") return GainSchedule::kPerStep;
  if (name == "one-step-ahead") return GainSchedule::kOneStepAhead;
  throw std::invalid_argument("unknown gain schedule '" + name + "' (held, per-step, one-step-ahead)");
}
DerivativeSignal parse_derivative(const std::string& name) {
  if (name == "error-difference") return DerivativeSignal::kErrorDifference;
  if (name == "velocity-error") return DerivativeSignal::kVelocityError;
  throw std::invalid_argument("unknown derivative signal '" + name + "' (error-difference, velocity-error)");
}
// What --gain-centre NAME asks for: the centre of Theta, and whose gains the controller starts
// from (fixed, tuned: the fixed or the tuned PID's, which then are the centre's initial gains).
struct GainCentre {
  enum class Start { kSettings, kFixed, kTuned };
  GainRegularization regularization;
  Start start;
};
GainCentre parse_gain_centre(const std::string& name) {
  using R = GainRegularization;
  using S = GainCentre::Start;
  static const std::pair<const char*, GainCentre> kNames[] = {
      {"zero", {R::kTowardsZero, S::kSettings}},
      {"initial", {R::kTowardsInitialGains, S::kSettings}},
      {"fixed", {R::kTowardsInitialGains, S::kFixed}},
      {"tuned", {R::kTowardsInitialGains, S::kTuned}},
      {"last", {R::kTowardsLastGains, S::kSettings}},
      {"initial-pd", {R::kTowardsInitialProportionalDerivative, S::kSettings}},
      {"fixed-pd", {R::kTowardsInitialProportionalDerivative, S::kFixed}},
      {"tuned-pd", {R::kTowardsInitialProportionalDerivative, S::kTuned}}};
  std::string known;
  for (const auto& [known_name, centre] : kNames) {
    if (name == known_name) return centre;
    known += (known.empty() ? "" : ", ") + std::string(known_name);
  }
  throw std::invalid_argument("unknown gain centre '" + name + "' (" + known + ")");
}
IntegralForm parse_integral_form(const std::string& name) {
  if (name == "error") return IntegralForm::kErrorIntegral;
  if (name == "gain-weighted") return IntegralForm::kGainWeighted;
  throw std::invalid_argument("unknown integral form '" + name + "' (error, gain-weighted)");
}
AntiWindupStrategy parse_anti_windup(const std::string& name) {
  if (name == "conditional") return AntiWindupStrategy::kConditionalIntegration;
  if (name == "back-calculation") return AntiWindupStrategy::kBackCalculation;
  throw std::invalid_argument("unknown anti-windup strategy '" + name + "' (conditional, back-calculation)");
}
// What --bias-restart NAME restarts after a jump of the model bias (StateEstimatorSettings).
struct BiasRestart {
  bool running_mean = false;
  bool estimate = false;
};
BiasRestart parse_bias_restart(const std::string& name) {
  if (name == "none") return {false, false};
  if (name == "mean") return {true, false};
  if (name == "estimate") return {false, true};
  if (name == "both") return {true, true};
  throw std::invalid_argument("unknown bias restart '" + name + "' (none, mean, estimate, both)");
}
Quadrature parse_quadrature(const std::string& name) {
  if (name == "trapezoid") return Quadrature::kTrapezoid;
  if (name == "simpson") return Quadrature::kSimpson;
  throw std::invalid_argument("unknown quadrature '" + name + "' (trapezoid, simpson)");
}

// The weights read from `path` as Net, refused unless they are a model of the scenario's plant:
// its state and input sizes, its name and its interval.
template <class Net>
PinnModel<Net> load_for(const MlpWeights& weights, const std::string& path, const Scenario& sc) {
  PinnModel<Net> model = detail::with_path(path, [&] { return PinnModel<Net>::from_weights(weights); });
  if (model.state_size() != sc.state_size() || model.input_size() != sc.input_size()) {
    throw std::invalid_argument("model " + path + " has " + std::to_string(model.state_size()) + " states and " +
                                std::to_string(model.input_size()) + " inputs; scenario " + sc.name + "'s plant has " +
                                std::to_string(sc.state_size()) + " and " + std::to_string(sc.input_size()));
  }
  if (model.plant != sc.plant) {
    throw std::invalid_argument("model " + path + " was trained for plant '" + model.plant + "'; scenario " + sc.name +
                                " runs plant '" + sc.plant + "'");
  }
  if (std::fabs(model.dt - sc.dt) > 1e-12 * sc.dt) {
    throw std::invalid_argument("model " + path + " has dT " + std::to_string(model.dt) + " s; scenario " + sc.name +
                                " runs at " + std::to_string(sc.dt) + " s");
  }
  return model;
}

// AdaptivePid on a PINN; with `fixed` the fixed-gain PID (same law, gains never adapted): the
// paper's gains, or --gains, or for "tuned" the scenario's grid-tuned gains.
template <class Net, class Constraint>
class AdaptiveLoop : public LoopController {
 public:
  using Controller = AdaptivePid<Net, 20, Constraint>;
  using Scalar = typename Net::Scalar;

  AdaptiveLoop(PinnModel<Net> model, const Scenario& sc, const RunOptions& options, bool fixed,
               const Constraint& constraint)
      : model_(std::make_unique<PinnModel<Net>>(std::move(model))) {
    // The scenario's numbers in the controller's scalar type (a copy where that is double).
    const auto as_scalar = [](const Eigen::VectorXd& v) -> Eigen::Matrix<Scalar, Eigen::Dynamic, 1> {
      return v.cast<Scalar>();
    };
    auto s = model_->default_settings();
    s.state_weight = as_scalar(options.error_weight.value_or(1.0) * sc.state_weight);
    s.terminal_weight = static_cast<Scalar>(options.terminal_weight) * s.state_weight;
    s.input_weight = as_scalar(options.input_weight * sc.input_weight);
    s.input_box.lower = as_scalar(sc.input_lower);
    s.input_box.upper = as_scalar(sc.input_upper);
    s.gain_lower = as_scalar(sc.gain_lower);
    s.gain_upper = as_scalar(sc.gain_upper);
    // --gain-centre fixed (tuned): start from, and regularise towards, the fixed (tuned) PID's
    // gains; fixed-pd (tuned-pd) towards their Kp and Kd, Ki towards 0.
    const GainCentre centre = parse_gain_centre(options.gain_centre);
    const bool centred = centre.start != GainCentre::Start::kSettings;
    const bool tuned = options.controller == "tuned" || (!fixed && centre.start == GainCentre::Start::kTuned);
    const Eigen::VectorXd& fixed_gains = tuned ? sc.tuned_gains : (options.gains.size() ? options.gains : sc.fixed_gains);
    if (fixed_gains.size() != sc.fixed_gains.size()) {
      throw std::invalid_argument(tuned
                                      ? "scenario " + sc.name + " has no tuned gains (tools/tune_fixed_pid.py)"
                                      : "--gains needs " + std::to_string(sc.fixed_gains.size()) + " values (" +
                                            std::to_string(fixed_gains.size()) + " given)");
    }
    if (fixed || centred) s.initial_gains = as_scalar(fixed_gains);
    if (options.fallback_gains != "" && options.fallback_gains != "held" && options.fallback_gains != "fixed") {
      throw std::invalid_argument("unknown fallback gains '" + options.fallback_gains + "' (held, fixed)");
    }
    if (!fixed && options.fallback_gains == "fixed") s.fallback_gains = as_scalar(fixed_gains);
    s.horizon = options.horizon > 0 ? options.horizon : sc.horizon;
    s.max_iterations = options.max_iterations >= 0 ? options.max_iterations : sc.max_iterations;
    if (options.budget_us > 0.0) s.budget_us = options.budget_us;
    s.deterministic = options.deterministic;
    s.gain_schedule = parse_schedule(options.gain_schedule);
    s.derivative_signal = parse_derivative(options.derivative);
    s.quadrature = parse_quadrature(options.quadrature);
    s.regularization_weight = static_cast<Scalar>(options.regularization >= 0.0 ? options.regularization : sc.regularization);
    if (options.mu_scale == "box") {
      // A gain whose box is {0} cannot move: scale 1 there rather than a weight of 1/0.
      s.gain_regularization_scale = as_scalar(sc.gain_lower.cwiseAbs().cwiseMax(sc.gain_upper.cwiseAbs()).unaryExpr(
          [](double magnitude) { return magnitude > 0.0 ? magnitude : 1.0; }));
    } else if (options.mu_scale != "one") {
      throw std::invalid_argument("unknown mu scale '" + options.mu_scale + "' (one, box)");
    }
    if (options.input_rate_weight != 0.0) {
      s.input_rate_weight.setConstant(static_cast<Scalar>(options.input_rate_weight));
    } else {
      s.input_rate_weight = as_scalar(options.relative_input_rate * sc.input_weight);
    }
    s.gain_regularization = centre.regularization;
    s.gain_smoothness_weight = options.gain_smoothness;
    if (options.learning_rate > 0.0) s.adam.learning_rate = options.learning_rate;
    if (options.optimiser == "lbfgs") {
      s.optimiser = Optimiser::kLbfgs;
    } else if (options.optimiser != "adam") {
      throw std::invalid_argument("unknown optimiser '" + options.optimiser + "' (adam, lbfgs)");
    }
    if (options.carry_adam_moments) s.adam.reset_moments_each_step = false;
    s.derivative_filter_time = options.derivative_filter;
    s.anti_windup_strategy = parse_anti_windup(options.anti_windup);
    s.integral_form = parse_integral_form(options.integral_form);
    const BiasRestart restart = parse_bias_restart(options.estimator_bias_restart);
    if (options.tracking_time_constant > 0.0) s.tracking_time_constant = options.tracking_time_constant;
    if (options.input_rate_limit > 0.0) s.input_rate_limit.setConstant(options.input_rate_limit);
    for (int i : sc.controlled) {
      s.setpoint_weight(i) = options.setpoint_weight;
      s.derivative_setpoint_weight(i) = options.derivative_setpoint_weight;
      s.error_deadband(i) = options.error_deadband;
      s.error_penalty_width(i) = options.error_penalty_width.value_or(0.0) * 0.5 *
                                 (s.state_domain.upper(i) - s.state_domain.lower(i));
    }
    if (options.barrier_rho_start > 0.0) s.barrier.rho_start = options.barrier_rho_start;
    if (options.barrier_rho_end > 0.0) s.barrier.rho_end = options.barrier_rho_end;
    if (options.estimator_state_gain >= 0.0) {
      s.estimator.enabled = true;
      s.estimator.state_gain.setConstant(options.estimator_state_gain);
      s.estimator.disturbance_gain.setZero();
      for (int i : sc.controlled) s.estimator.disturbance_gain(i) = options.estimator_disturbance_gain;
      s.estimator.model_bias_gain.setConstant(options.estimator_model_bias_gain);
      s.estimator.model_bias_fast_gain.setZero();
      for (int i : sc.controlled) s.estimator.model_bias_fast_gain(i) = options.estimator_model_bias_fast_gain;
      if (options.estimator_model_bias_jump > 0.0) s.estimator.model_bias_jump = options.estimator_model_bias_jump;
      s.estimator.model_bias_jump_needs_flag = options.estimator_bias_jump_needs_flag.value_or(false);
      s.estimator.model_bias_running_mean = restart.running_mean;
      s.estimator.estimate_restart = restart.estimate;
      s.estimator.model_bias_from_measurements = options.estimator_bias_from_measurements;
      s.estimator.model_bias_clipped = options.estimator_bias_clipped.value_or(false);
      s.estimator.model_distrust_share = options.estimator_model_distrust_share;
    }
    model_->check_fits(s);
    pid_ = std::make_unique<Controller>(model_->net, s, constraint);
    if (fixed) pid_->freeze_gains(true);
    // Warm-up at the initial state, as a deployment would do before closing the loop.
    const typename Controller::State x0 = (options.x0.size() ? options.x0 : sc.x0).template cast<Scalar>();
    pid_->calibrate(x0, sc.reference_window(0.0, s.horizon).template cast<Scalar>());
  }

  ControllerOutput step(const Eigen::VectorXd& measured, const Eigen::MatrixXd& window) override {
    const typename Controller::State x = measured.cast<Scalar>();
    const auto& r = pid_->step(x, window.cast<Scalar>());
    ControllerOutput out;
    out.input = r.input.template cast<double>();
    out.gains = r.gains.template cast<double>();
    out.cost = static_cast<double>(r.cost);
    out.iterations = r.iterations;
    out.compute_us = r.compute_us;
    out.status = to_string(r.status);
    // The state this step acted on (also with frozen gains).
    out.estimate = pid_->predicted_state(0).template cast<double>();
    out.model_bias = r.model_bias.template cast<double>();
    return out;
  }
  void freeze() override { pid_->freeze_gains(true); }
  void set_budget_us(double budget_us) override { pid_->set_budget_us(budget_us); }
  void set_max_iterations(int iterations) override { pid_->set_max_iterations(iterations); }

 private:
  std::unique_ptr<PinnModel<Net>> model_;
  std::unique_ptr<Controller> pid_;
};

#if PINNPID_HAS_MPC_BASELINES
template <class Model>
class MpcLoop : public LoopController {
 public:
  MpcLoop(std::unique_ptr<Model> model, const Scenario& sc, const RunOptions& options) : model_(std::move(model)) {
    InputSequenceMpcSettings s;
    s.horizon = options.horizon > 0 ? options.horizon : sc.horizon;
    s.dt = sc.dt;
    s.state_weight = sc.state_weight;
    s.terminal_weight = sc.state_weight;
    s.input_weight = sc.input_weight;
    s.input_lower = sc.input_lower;
    s.input_upper = sc.input_upper;
    if (options.max_iterations >= 0) s.max_iterations = options.max_iterations;
    s.budget_us = options.budget_us > 0.0 ? options.budget_us : 1e5 * sc.dt;
    if (options.deterministic) s.budget_us = 0.0;
    mpc_ = std::make_unique<InputSequenceMpc<Model>>(*model_, s);
  }
  ControllerOutput step(const Eigen::VectorXd& measured, const Eigen::MatrixXd& window) override {
    const InputSequenceMpcResult r = mpc_->step(measured, window);
    ControllerOutput out;
    out.input = r.input;
    out.gains.resize(0);
    out.cost = r.cost;
    out.iterations = r.iterations;
    out.compute_us = r.compute_us;
    out.status = r.status;
    return out;
  }

 private:
  std::unique_ptr<Model> model_;
  std::unique_ptr<InputSequenceMpc<Model>> mpc_;
};

#endif  // PINNPID_HAS_MPC_BASELINES

// Weights with exactly FixedNet's layer sizes run on the compiled fixed-size path, any other
// file within the capacity on RuntimeNet (double; a float FixedNet refuses other files, so that
// the runner compiles one float controller per plant, not a runtime-sized one too).
template <class FixedNet, class Constraint>
std::unique_ptr<LoopController> adaptive_loop(const MlpWeights& weights, const std::string& path, const Scenario& sc,
                                              const RunOptions& options, bool fixed, const Constraint& constraint) {
  if (weights.layer_sizes == FixedNet::layer_sizes()) {
    return std::make_unique<AdaptiveLoop<FixedNet, Constraint>>(load_for<FixedNet>(weights, path, sc), sc, options, fixed,
                                                                constraint);
  }
  if constexpr (std::is_same_v<typename FixedNet::Scalar, float>) {
    throw std::invalid_argument("scalar float needs the architecture of plant " + sc.plant + "'s committed model; " +
                                path + " has another (run it with scalar double)");
  } else {
    return std::make_unique<AdaptiveLoop<RuntimeNet, Constraint>>(load_for<RuntimeNet>(weights, path, sc), sc, options,
                                                                  fixed, constraint);
  }
}

// The PID controller (adaptive, fixed or tuned) on Net, with the plant's stability constraint
// where the scenario asks for it.
template <class Registration, class Net>
std::unique_ptr<LoopController> pid_loop(const MlpWeights& weights, const std::string& path, const Scenario& sc,
                                         const RunOptions& options, bool fixed) {
  const auto constraint = Registration::stability_constraint();
  if constexpr (std::decay_t<decltype(constraint)>::kActive) {
    if (sc.stability_constraint && !fixed) return adaptive_loop<Net>(weights, path, sc, options, fixed, constraint);
  } else if (sc.stability_constraint) {
    throw std::invalid_argument("scenario " + sc.name + ": plant " + sc.plant + " has no stability constraint");
  }
  return adaptive_loop<Net>(weights, path, sc, options, fixed, NoGainConstraint{});
}

#if PINNPID_HAS_MPC_BASELINES
template <class FixedNet>
std::unique_ptr<LoopController> pinn_mpc_loop(const MlpWeights& weights, const std::string& path, const Scenario& sc,
                                              const RunOptions& options) {
  if (weights.layer_sizes == FixedNet::layer_sizes()) {
    return std::make_unique<MpcLoop<FixedNet>>(std::make_unique<FixedNet>(load_for<FixedNet>(weights, path, sc).net), sc,
                                               options);
  }
  return std::make_unique<MpcLoop<RuntimeNet>>(
      std::make_unique<RuntimeNet>(load_for<RuntimeNet>(weights, path, sc).net), sc, options);
}
#endif  // PINNPID_HAS_MPC_BASELINES

// The controller `options.controller` for the scenario's plant (its registration).
template <class Registration>
std::unique_ptr<LoopController> make_controller(Registration, const Scenario& sc, const RunOptions& options,
                                                const std::string& path,
                                                [[maybe_unused]] const typename Registration::Plant& real_plant) {
  using Net = FixedNet<Registration>;
  const std::string& name = options.controller;
  if (name == "adaptive" || name == "fixed" || name == "tuned") {
    const bool fixed = name != "adaptive";
    const MlpWeights weights = read_weight_file(path);
    if (options.scalar == "float") {
      return pid_loop<Registration, FixedNet<Registration, float>>(weights, path, sc, options, fixed);
    }
    return pid_loop<Registration, Net>(weights, path, sc, options, fixed);
  }
#if PINNPID_HAS_MPC_BASELINES
  if (name == "pinn-mpc") return pinn_mpc_loop<Net>(read_weight_file(path), path, sc, options);
  if (name == "nominal-mpc") {
    using Flow = PlantFlow<typename Registration::Plant>;
    return std::make_unique<MpcLoop<Flow>>(std::make_unique<Flow>(real_plant), sc, options);
  }
#else
  if (name == "pinn-mpc" || name == "nominal-mpc") {
    throw std::invalid_argument("controller '" + name + "' needs the Ipopt baselines (configure with "
                                "PINNPID_BUILD_BASELINES=ON)");
  }
#endif
  throw std::invalid_argument("unknown controller '" + name + "' (adaptive, fixed, tuned, pinn-mpc, nominal-mpc)");
}

// The calling thread's CPU time [us]: excludes the time it was descheduled, and on a KVM guest
// with steal-time accounting, the time the host preempted its virtual CPU.
double thread_cpu_us() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e6 * static_cast<double>(ts.tv_sec) + 1e-3 * static_cast<double>(ts.tv_nsec);
}

}  // namespace

double percentile(std::vector<double> values, double q) {
  if (values.empty()) return kNaN;
  std::sort(values.begin(), values.end());
  return values[static_cast<std::size_t>(q * static_cast<double>(values.size() - 1))];
}

Fault parse_fault(const std::string& text) {
  const auto at = text.find('@');
  const auto plus = text.find('+', at == std::string::npos ? 0 : at);
  if (at == std::string::npos || plus == std::string::npos) {
    throw std::invalid_argument("fault '" + text + "': expected KIND@START+STEPS, e.g. dropout@10+3");
  }
  Fault f;
  f.kind = text.substr(0, at);
  static const char* kinds[] = {"dropout", "stuck", "spikes", "actuator-half", "payload", "budget-cut"};
  bool known = false;
  for (const char* k : kinds) known = known || f.kind == k;
  if (!known) {
    throw std::invalid_argument("fault '" + text + "': unknown kind '" + f.kind +
                                "' (dropout, stuck, spikes, actuator-half, payload, budget-cut)");
  }
  try {
    f.start = std::stod(text.substr(at + 1, plus - at - 1));
    f.steps = std::stoi(text.substr(plus + 1));
  } catch (const std::exception&) {
    throw std::invalid_argument("fault '" + text + "': START and STEPS must be numbers");
  }
  if (f.steps < 1 || f.start < 0.0) throw std::invalid_argument("fault '" + text + "': need START >= 0 and STEPS >= 1");
  return f;
}

std::vector<std::pair<std::string, double>> parse_plant_parameters(const std::string& text) {
  std::vector<std::pair<std::string, double>> parameters;
  std::size_t begin = 0;
  while (begin <= text.size()) {
    const std::size_t end = std::min(text.find(',', begin), text.size());
    const std::string item = text.substr(begin, end - begin);
    const auto equals = item.find('=');
    if (equals == std::string::npos || equals == 0) {
      throw std::invalid_argument("plant parameters '" + text + "': expected NAME=VALUE[,NAME=VALUE...], got '" + item +
                                  "'");
    }
    double value = 0.0;
    try {
      std::size_t used = 0;
      value = std::stod(item.substr(equals + 1), &used);
      if (used != item.size() - equals - 1) throw std::invalid_argument("trailing characters");
    } catch (const std::exception&) {
      throw std::invalid_argument("plant parameters '" + text + "': the value of '" + item.substr(0, equals) +
                                  "' is not a number");
    }
    parameters.emplace_back(item.substr(0, equals), value);
    begin = end + 1;
  }
  return parameters;
}

PlantChange parse_plant_change(const std::string& text) {
  const auto colon = text.find(':');
  if (colon == std::string::npos) {
    throw std::invalid_argument("plant change '" + text + "': expected TIME:NAME=VALUE[,NAME=VALUE...], e.g. 20:mass=1.3");
  }
  PlantChange change;
  try {
    std::size_t used = 0;
    change.time = std::stod(text.substr(0, colon), &used);
    if (used != colon) throw std::invalid_argument("trailing characters");
  } catch (const std::exception&) {
    throw std::invalid_argument("plant change '" + text + "': TIME must be a number");
  }
  if (!(change.time >= 0.0)) throw std::invalid_argument("plant change '" + text + "': need TIME >= 0");
  change.parameters = parse_plant_parameters(text.substr(colon + 1));
  return change;
}

namespace {

// The plant's parameters with `given` set by name; an unknown name or a non-finite value is an
// error naming it (and the known names).
template <class Plant>
typename Plant::Params with_parameters(typename Plant::Params params,
                                       const std::vector<std::pair<std::string, double>>& given) {
  for (const auto& [name, value] : given) {
    if (!std::isfinite(value)) {
      throw std::invalid_argument("plant " + std::string(Plant::name()) + ": parameter '" + name + "' must be finite");
    }
    if (!set_named_value(params, name, value)) {
      throw std::invalid_argument("plant " + std::string(Plant::name()) + ": unknown parameter '" + name + "' (" +
                                  parameter_names(params) + ")");
    }
  }
  return params;
}

bool active(const Fault& f, double t, double dt) {
  if (f.kind == "payload") return t >= f.start - 1e-9;
  return t >= f.start - 1e-9 && t < f.start + f.steps * dt - 1e-9;
}

// Recovery: the controlled coordinates back within this distance of the fault-free run.
constexpr double kFaultRecoveryBand = 0.02;
// The payload fault: the registration's with_payload(kPayloadFactor), +20 %.
constexpr double kPayloadFactor = 1.2;

bool is_normal_status(const std::string& status) {
  return status == "converged" || status == "iteration_limit" || status == "budget_exhausted" ||
         status == "gains_frozen" || status == "manual" || status == "acceptable" || status == "-";
}

}  // namespace

FrozenLoop analyse_frozen_loop(double kp, double ki, double kd, double mass, double damping, double stiffness) {
  // Closed loop M s^3 + (D + Kd) s^2 + (K + Kp) s + Ki (Ki > 0), or M s^2 + (D + Kd) s + K + Kp.
  // Ki < 0 makes the constant coefficient negative: a right-half-plane root. Ki == 0 leaves the
  // PD loop's quadratic (the root at s = 0 of the cubic form cancels with the integrator).
  const double a2 = damping + kd, a1 = stiffness + kp;
  const bool stable = ki > 0.0    ? (a2 > 0.0 && a1 > 0.0 && a2 * a1 > mass * ki)
                      : ki == 0.0 ? (a2 > 0.0 && a1 > 0.0)
                                  : false;
  const auto loop = [&](double w) {
    const std::complex<double> s(0.0, w);
    return (kp + ki / s + kd * s) / (mass * s * s + damping * s + stiffness);
  };
  double distance = std::numeric_limits<double>::infinity();
  double crossover = kNaN;
  const int points = 4000;
  double previous_w = 0.0, previous_gain = 0.0;
  for (int i = 0; i < points; ++i) {
    const double w = std::pow(10.0, -3.0 + 6.0 * i / (points - 1));
    const std::complex<double> l = loop(w);
    distance = std::min(distance, std::abs(1.0 + l));
    const double gain = std::abs(l);
    if (i > 0 && (previous_gain - 1.0) * (gain - 1.0) <= 0.0) {
      double lo = previous_w, hi = w;  // bisection on log |L| between the grid points
      for (int b = 0; b < 60; ++b) {
        const double mid = std::sqrt(lo * hi);
        ((std::abs(loop(lo)) - 1.0) * (std::abs(loop(mid)) - 1.0) <= 0.0 ? hi : lo) = mid;
      }
      crossover = std::sqrt(lo * hi);  // the last (highest) crossing wins
    }
    previous_w = w;
    previous_gain = gain;
  }
  return {stable ? distance : -distance, crossover};
}

RunMetrics compute_metrics(const Scenario& sc, const std::vector<TrajectoryRow>& rows) {
  RunMetrics m;
  const int steps = static_cast<int>(rows.size()) - 1;  // the last row is the end state
  std::vector<double> starts;
  for (const ReferenceStep& step : sc.reference) {
    if (step.time < sc.duration) starts.push_back(step.time);
  }
  for (int c : sc.controlled) {
    CoordinateMetrics cm;
    cm.index = c;
    for (int k = 0; k < steps; ++k) {
      const double e = rows[static_cast<std::size_t>(k)].reference(c) - rows[static_cast<std::size_t>(k)].x(c);
      cm.iae += std::fabs(e) * sc.dt;
      cm.ise += e * e * sc.dt;
    }
    for (std::size_t s = 0; s < starts.size(); ++s) {
      const double t0 = starts[s];
      const double t1 = s + 1 < starts.size() ? starts[s + 1] : sc.duration;
      const Eigen::VectorXd target = sc.reference_at(t0);
      const Eigen::VectorXd before =
          s > 0 ? sc.reference_at(starts[s - 1]) : (rows.empty() ? Eigen::VectorXd(sc.x0) : rows.front().x);
      double largest = 0.0;
      for (int other : sc.controlled) largest = std::max(largest, std::fabs(target(other) - before(other)));
      const double size = target(c) - before(c);
      const double band = 0.02 * (std::fabs(size) > 1e-12 ? std::fabs(size) : largest);
      double settled_at = kNaN, peak = 0.0, tail_sum = 0.0, after = 0.0, after5 = 0.0, late_sum = 0.0;
      int tail_count = 0, late_count = 0;
      for (int k = 0; k <= steps; ++k) {
        const TrajectoryRow& row = rows[static_cast<std::size_t>(k)];
        // Segment [t0, t1); the last one also holds the end state at t1 = duration.
        const bool last = s + 1 == starts.size();
        if (row.t < t0 - 1e-9 || (last ? row.t > t1 + 1e-9 : row.t > t1 - 1e-9)) continue;
        const double e = target(c) - row.x(c);
        if (std::fabs(e) > band) {
          settled_at = kNaN;
        } else if (std::isnan(settled_at)) {
          settled_at = row.t - t0;
        }
        if (std::fabs(size) > 1e-12) peak = std::max(peak, -e * (size > 0 ? 1.0 : -1.0));
        if (row.t >= t1 - 2.0 - 1e-9) {
          tail_sum += std::fabs(e);
          ++tail_count;
        }
        if (row.t >= t1 - 5.0 - 1e-9) {
          late_sum += std::fabs(e);
          ++late_count;
        }
        if (row.t >= t0 + 2.0 - 1e-9) after = std::max(after, std::fabs(e));
        if (row.t >= t0 + 5.0 - 1e-9) after5 = std::max(after5, std::fabs(e));
      }
      cm.step_times.push_back(t0);
      cm.settling_time.push_back(band > 0.0 ? settled_at : kNaN);
      cm.overshoot.push_back(std::fabs(size) > 1e-12 ? peak / std::fabs(size) : kNaN);
      cm.steady_state_error.push_back(tail_count ? tail_sum / tail_count : kNaN);
      cm.max_error_after_2s.push_back(after);
      cm.max_error_after_5s.push_back(after5);
      cm.late_error.push_back(late_count ? late_sum / late_count : kNaN);
    }
    m.coordinates.push_back(cm);
  }
  if (steps > 0) {
    m.input_total_variation.assign(static_cast<std::size_t>(rows.front().input.size()), 0.0);
    for (int k = 1; k < steps; ++k) {
      const Eigen::VectorXd change = rows[static_cast<std::size_t>(k)].input - rows[static_cast<std::size_t>(k - 1)].input;
      for (Eigen::Index i = 0; i < change.size(); ++i) m.input_total_variation[static_cast<std::size_t>(i)] += std::fabs(change(i));
    }
  }
  std::vector<double> compute, cpu;
  for (int k = 0; k < steps; ++k) {
    const TrajectoryRow& row = rows[static_cast<std::size_t>(k)];
    m.status_share[row.status] += 1.0 / steps;
    compute.push_back(row.compute_us);
    cpu.push_back(row.cpu_us);
  }
  m.compute_median_us = percentile(compute, 0.5);
  m.compute_p99_us = percentile(compute, 0.99);
  m.compute_max_us = percentile(compute, 1.0);
  m.compute_cpu_median_us = percentile(cpu, 0.5);
  m.compute_cpu_p99_us = percentile(cpu, 0.99);
  m.compute_cpu_max_us = percentile(cpu, 1.0);
  const std::optional<SecondOrderPlant> second_order =
      with_plant(sc.plant, [](auto registration) { return decltype(registration)::second_order(); });
  if (second_order && !rows.empty() && rows.front().gains.size() == 3) {
    const SecondOrderPlant& p = *second_order;
    double sum = 0.0;
    int count = 0;
    m.min_stability_margin = std::numeric_limits<double>::infinity();
    for (int k = 0; k < steps; ++k) {
      const Eigen::VectorXd& g = rows[static_cast<std::size_t>(k)].gains;
      const FrozenLoop f = analyse_frozen_loop(g(0), g(1), g(2), p.mass, p.damping, p.stiffness);
      m.margin_t.push_back(rows[static_cast<std::size_t>(k)].t);
      m.stability_margin.push_back(f.stability_margin);
      m.crossover_rad_s.push_back(f.crossover_rad_s);
      m.min_stability_margin = std::min(m.min_stability_margin, f.stability_margin);
      if (std::isfinite(f.crossover_rad_s)) {
        sum += f.crossover_rad_s;
        ++count;
      }
    }
    m.mean_crossover_rad_s = count ? sum / count : kNaN;
  }
  return m;
}

std::vector<FaultMetrics> compute_fault_metrics(const Scenario& sc, const std::vector<TrajectoryRow>& rows,
                                                const std::vector<TrajectoryRow>& nominal, const std::vector<Fault>& faults) {
  std::vector<FaultMetrics> out;
  const int steps = static_cast<int>(rows.size()) - 1;
  // Excess tracking error of the controlled coordinates over the same run without faults.
  const auto excess = [&](int k) {
    double d = 0.0;
    for (int c : sc.controlled) {
      const TrajectoryRow& row = rows[static_cast<std::size_t>(k)];
      const TrajectoryRow& base = nominal[static_cast<std::size_t>(k)];
      d = std::max(d, std::fabs(row.reference(c) - row.x(c)) - std::fabs(base.reference(c) - base.x(c)));
    }
    return d;
  };
  for (const Fault& f : faults) {
    FaultMetrics fm;
    fm.fault = f;
    fm.end = f.kind == "payload" ? sc.duration : f.start + f.steps * sc.dt;
    fm.band = kFaultRecoveryBand;
    for (int k = 0; k < steps; ++k) {
      const TrajectoryRow& row = rows[static_cast<std::size_t>(k)];
      const Eigen::VectorXd& u = row.input;
      fm.inputs_admissible = fm.inputs_admissible && u.allFinite() && (u.array() >= sc.input_lower.array()).all() &&
                             (u.array() <= sc.input_upper.array()).all();
      if (!active(f, row.t, sc.dt)) continue;
      ++fm.statuses[row.status];
      if (!is_normal_status(row.status)) ++fm.flagged_steps;
    }
    // From the fault's end (payload: its start; the change is permanent) until the excess error
    // stays within the band up to the next reference change (or the end of the run).
    const double from = f.kind == "payload" ? f.start : fm.end;
    double until = sc.duration;
    for (const ReferenceStep& step : sc.reference) {
      if (step.time > from + 1e-9) until = std::min(until, step.time);
    }
    double recovered = kNaN;
    for (int k = 0; k <= steps; ++k) {
      const TrajectoryRow& row = rows[static_cast<std::size_t>(k)];
      if (row.t < f.start - 1e-9 || row.t > until + 1e-9) continue;
      fm.max_error_during = std::max(fm.max_error_during, excess(k));
      if (row.t < from - 1e-9) continue;
      if (excess(k) > fm.band) {
        recovered = kNaN;
      } else if (std::isnan(recovered)) {
        recovered = row.t - from;
      }
    }
    fm.recovery_s = recovered;
    out.push_back(fm);
  }
  return out;
}

void set_estimator_gains(RunOptions& options, const std::vector<double>& gains, const std::string& what) {
  bool in_unit_interval = true;
  for (double g : gains) in_unit_interval = in_unit_interval && g >= 0.0 && g <= 1.0;
  if (gains.size() < 2 || gains.size() > 4 || !in_unit_interval) {
    throw std::invalid_argument(what + " needs L,LD, L,LD,LW or L,LD,LW,LF, each in [0, 1]");
  }
  options.estimator_state_gain = gains[0];
  options.estimator_disturbance_gain = gains[1];
  options.estimator_model_bias_gain = gains.size() >= 3 ? gains[2] : 0.0;
  options.estimator_model_bias_fast_gain = gains.size() == 4 ? gains[3] : 0.0;
}

namespace {

// The preset's settings where the options leave them at their "not given" values; for the
// adaptive controller only (fixed and tuned run the same controller with frozen gains, which
// must stay the plain PID law on the measurement; the MPCs have their own settings).
RunOptions resolve_preset(const Scenario& sc, RunOptions options) {
  if (options.preset != "paper" && options.preset != "offset-free") {
    throw std::invalid_argument("unknown preset '" + options.preset + "' (paper, offset-free)");
  }
  // Checked for every controller (the fixed PIDs and the MPCs ignore it), before any is built.
  if (!(options.estimator_model_distrust_share >= 0.0 && options.estimator_model_distrust_share < 1.0)) {
    throw std::invalid_argument("model_distrust must lie in [0, 1)");
  }
  if (options.scalar != "double" && options.scalar != "float") {
    throw std::invalid_argument("unknown scalar '" + options.scalar + "' (double, float)");
  }
  if (options.preset == "paper" || options.controller != "adaptive") return options;
  if (options.input_rate_weight == 0.0 && options.relative_input_rate == 0.0) options.relative_input_rate = 3000.0;
  // The preset's horizon, not the scenario's (the paper's 20): Scenario::offset_free_horizon says why.
  if (options.horizon <= 0) options.horizon = sc.offset_free_horizon;
  // The barrier's ramp ends at 1/rho = 10 instead of the paper's 1e3: a step at a budget runs
  // 200-600 iterations, all but the ramp's 100 at the end weight, and 1e3 there pushes Ki
  // towards 0 (msd-servo-stable at 20 ms: first settling 3.0 s against 2.2 s, late errors 2.9e-3
  // and 7.2e-3 m against 1.3e-3 and 3.9e-3; the margin stays positive: docs/results.md).
  if (options.barrier_rho_end <= 0.0) options.barrier_rho_end = 0.1;
  // Out of the model's domain the fixed PID instead of the model's last gains: on the
  // manipulator, whose gain box lets Ki be negative, a held negative Ki ran away on one poor
  // mismatch model (IAE 344 against 35.4 with the fixed gains; docs/mismatch.md). No bar case
  // leaves the domain.
  if (options.fallback_gains.empty()) options.fallback_gains = "fixed";
  // The bars are IAEs, and e'Q e weighs a large error far more than a small one. A pseudo-Huber
  // of width d = 0.03 h on the controlled coordinates, with Q scaled by h / (2 d), costs an error
  // beyond d as q h |e| (the IAE, weighted as the quadratic at half the box) and one within d as
  // q h e^2 / (2 d) (docs/results.md: at 100 deterministic iterations 82 of 87 bars against 77
  // with e'Q e).
  // A width or weight given out of range goes on to the controller, which refuses it by name.
  if (!options.error_penalty_width) options.error_penalty_width = 0.03;
  if (!options.error_weight) {
    options.error_weight = *options.error_penalty_width > 0.0 ? 0.5 / *options.error_penalty_width : 1.0;
  }
  // Theta is charged once per step and the stage cost dT/2 (e'Q e + u'R u + du'S du) per
  // interval, so mu = dT/2 x the mean of R weighs a unit of ||F - F_c||^2 as a unit of u'R u
  // over one interval, in the scenario's weights; it scales with Q, so that the error weight
  // shifts the balance against the input terms alone (with mu unscaled the gains follow the
  // tanks' sensor noise: two-tank-levels' third step 1.9 x its late-error bound). Without the
  // error weight: 1e-3 on the manipulator and the MSD, 2.5e-6 on the dc-motor, 2.5e-3 on the
  // two tanks; a mu of 1e-3 on every plant held the dc-motor's Kp down (docs/results.md; the
  // smaller mu's cost at 100 fixed iterations per step, friction hunting after the dc-motor's
  // friction doubles: docs/mismatch.md).
  if (options.regularization < 0.0) {
    options.regularization = 0.5 * sc.dt * sc.input_weight.mean() * *options.error_weight;
  }
  if (options.estimator_state_gain < 0.0) {
    const double noise = options.noise >= 0.0 ? options.noise : sc.noise;
    options.estimator_state_gain = noise > 0.0 ? 0.05 : 1.0;
    options.estimator_disturbance_gain = 0.0;
    options.estimator_model_bias_gain = noise > 0.0 ? 0.05 : 0.3;
    options.estimator_bias_from_measurements = noise > 0.0;
    // With noise the slow bias gain takes ~20 steps to learn a load or an inflow; the change
    // detector follows one at 0.5 where the monitor flags the measurements (two-tank-disturbance
    // IAE 211 against 462; no other case changes: docs/results.md).
    if (noise > 0.0) {
      options.estimator_model_bias_fast_gain = 0.5;
      options.estimator_bias_jump_needs_flag = options.estimator_bias_jump_needs_flag.value_or(true);
    } else {
      // Without noise the bias's gain 0.3 would take a stuck sensor or a spike with it; a
      // clipped sample cannot (fault recoveries in docs/reliability.md). With noise the clip
      // would slow the change detector, which learns the same samples.
      options.estimator_bias_clipped = options.estimator_bias_clipped.value_or(true);
    }
  }
  return options;
}

}  // namespace

RunResult run_scenario(const Scenario& sc, const RunOptions& given) {
  const auto wall_start = std::chrono::steady_clock::now();
  const RunOptions options = resolve_preset(sc, given);
  const std::string path = !options.model_path.empty() ? options.model_path
                                                        : std::string(PINNPID_SOURCE_DIR) + "/models/" + sc.plant + ".pinn";
  // The plant changes of the scenario and of the options, in time order (a stable sort: at
  // equal times the options' come after the scenario's).
  std::vector<PlantChange> changes = sc.plant_changes;
  changes.insert(changes.end(), options.plant_changes.begin(), options.plant_changes.end());
  std::stable_sort(changes.begin(), changes.end(),
                   [](const PlantChange& a, const PlantChange& b) { return a.time < b.time; });
  // What the loop needs of the scenario's plant, from its registration.
  struct PlantParts {
    std::unique_ptr<LoopController> controller;
    // The simulated plant from t = 0 and after each of `changes` (each change applied on top of
    // the ones before it).
    std::vector<ZohSimulator> plants;
    ZohSimulator changed_plant;  // after a payload fault
    Eigen::VectorXd state_half_width;
    std::vector<std::string> state_names;
    std::string parameters;  // the real plant's, for the report
  };
  PlantParts parts = with_plant(sc.plant, [&](auto registration) {
    using Registration = decltype(registration);
    using Plant = typename Registration::Plant;
    const auto box = Plant::state_box();
    auto params = with_parameters<Plant>(typename Plant::Params{}, options.plant_parameters);
    const Plant real(params);
    std::string described;
    for (const auto& [name, value] : options.plant_parameters) {
      described += (described.empty() ? "" : ",") + name + "=" + std::to_string(value);
    }
    PlantParts made{make_controller(registration, sc, options, path, real),
                    {},
                    ZohSimulator(Registration::with_payload(kPayloadFactor)),
                    0.5 * (box.upper - box.lower).template cast<double>(),
                    Registration::state_names(),
                    described.empty() ? "default" : described};
    made.plants.emplace_back(real);
    for (const PlantChange& change : changes) {
      params = with_parameters<Plant>(params, change.parameters);
      made.plants.emplace_back(Plant(params));
    }
    return made;
  });
  std::unique_ptr<LoopController>& controller = parts.controller;
  const int horizon = options.horizon > 0 ? options.horizon : sc.horizon;
  const double noise = options.noise >= 0.0 ? options.noise : sc.noise;
  std::mt19937_64 rng(options.seed);
  std::normal_distribution<double> normal(0.0, 1.0);

  RunResult result;
  result.scenario = sc.name;
  result.controller = options.controller;
  result.plant = sc.plant;
  result.state_names = parts.state_names;
  result.dt = sc.dt;
  result.controlled = sc.controlled;
  if (options.controller == "adaptive" || options.controller == "fixed" || options.controller == "tuned") {
    result.gain_names = sc.gain_names;
  }
  result.settings = {{"model", options.controller == "nominal-mpc" ? "plant equations (RK4, 50 steps)" : path},
                     {"preset", options.controller == "adaptive" ? options.preset : "-"},
                     {"plant_parameters", parts.parameters},
                     {"plant_changes", std::to_string(changes.size())},
                     {"horizon", std::to_string(horizon)},
                     {"noise", std::to_string(noise)},
                     {"seed", std::to_string(options.seed)},
                     {"deterministic", options.deterministic ? "true" : "false"},
                     {"scalar", options.scalar},
                     {"budget_us", std::to_string(options.budget_us > 0.0 ? options.budget_us : 1e5 * sc.dt)},
                     {"gain_schedule", options.gain_schedule},
                     {"derivative", options.derivative},
                     {"quadrature", options.quadrature},
                     {"preview", options.preview ? "true" : "false"},
                     {"mu", number_text(options.regularization >= 0.0 ? options.regularization : sc.regularization)},
                     {"input_rate", options.input_rate_weight != 0.0 || options.relative_input_rate == 0.0
                                        ? std::to_string(options.input_rate_weight)
                                        : std::to_string(options.relative_input_rate) + " x R"},
                     {"gain_centre", options.gain_centre},
                     {"fallback_gains", options.controller != "adaptive"     ? "-"
                                        : options.fallback_gains.empty() ? "held"
                                                                         : options.fallback_gains},
                     {"mu_scale", options.mu_scale},
                     {"gain_smoothness", std::to_string(options.gain_smoothness)},
                     {"learning_rate", std::to_string(options.learning_rate > 0.0 ? options.learning_rate : AdamSettings{}.learning_rate)},
                     {"adam_moments", options.carry_adam_moments ? "carried" : "reset"},
                     {"optimiser", options.optimiser},
                     {"derivative_filter", std::to_string(options.derivative_filter)},
                     {"setpoint_weights", std::to_string(options.setpoint_weight) + "," +
                                              std::to_string(options.derivative_setpoint_weight)},
                     {"anti_windup", options.anti_windup},
                     {"integral_form", options.integral_form},
                     {"tracking_time_constant", std::to_string(options.tracking_time_constant)},
                     {"input_rate_limit", std::to_string(options.input_rate_limit)},
                     {"error_deadband", std::to_string(options.error_deadband)},
                     {"error_penalty_width", std::to_string(options.error_penalty_width.value_or(0.0)) + " x box half-width"},
                     {"error_weight", number_text(options.error_weight.value_or(1.0)) + " x Q"},
                     {"terminal_weight", std::to_string(options.terminal_weight) + " x Q"},
                     {"input_weight", std::to_string(options.input_weight) + " x R"},
                     // The ramp that ran (the preset's end included), where the scenario has a constraint.
                     {"barrier", std::to_string(options.barrier_rho_start > 0.0 ? options.barrier_rho_start
                                                                                : BarrierSettings{}.rho_start) + "," +
                                     std::to_string(options.barrier_rho_end > 0.0 ? options.barrier_rho_end
                                                                                  : BarrierSettings{}.rho_end)},
                     {"estimator", options.estimator_state_gain >= 0.0
                                       ? std::to_string(options.estimator_state_gain) + "," +
                                             std::to_string(options.estimator_disturbance_gain) + "," +
                                             std::to_string(options.estimator_model_bias_gain) +
                                             (options.estimator_model_bias_fast_gain > 0.0
                                                  ? "," + std::to_string(options.estimator_model_bias_fast_gain) +
                                                        (options.estimator_model_bias_jump > 0.0
                                                             ? " jump " + std::to_string(options.estimator_model_bias_jump)
                                                             : "") +
                                                        (options.estimator_bias_jump_needs_flag.value_or(false) ? " on flag" : "") +
                                                        (options.estimator_bias_restart != "none"
                                                             ? " restart " + options.estimator_bias_restart
                                                             : "")
                                                  : "") +
                                             (options.estimator_bias_from_measurements ? ",measurements" : "") +
                                             (options.estimator_bias_clipped.value_or(false) ? ",clipped" : "") +
                                             (options.estimator_model_distrust_share > 0.0
                                                  ? ",distrust " + std::to_string(options.estimator_model_distrust_share)
                                                  : "")
                                       : "off"}};

  const double budget_us = options.budget_us > 0.0 ? options.budget_us : 1e5 * sc.dt;
  // Spikes: additive noise of 10 x the scenario's relative level (1 % where it has none) of
  // the half-width of the plant's state box.
  const Eigen::VectorXd spike_sigma = 10.0 * (noise > 0.0 ? noise : 0.01) * parts.state_half_width;
  Eigen::VectorXd stuck_value;
  bool budget_cut = false;

  Eigen::VectorXd x = options.x0.size() ? options.x0 : sc.x0;
  if (x.size() != sc.state_size()) throw std::invalid_argument("--x0 needs " + std::to_string(sc.state_size()) + " values");
  const int steps = sc.steps();
  bool frozen = false;
  std::optional<PeriodicWake> wake;
  if (options.period_us > 0.0) wake.emplace(static_cast<std::int64_t>(options.period_us * 1e3));
  for (int k = 0; k < steps; ++k) {
    if (wake) wake->wait();
    const double t = k * sc.dt;
    if (sc.freeze_time >= 0.0 && !frozen && t >= sc.freeze_time - 1e-9) {
      controller->freeze();
      frozen = true;
    }
    bool spike = false;
    bool dropout = false, stuck = false, half = false, cut = false, payload = false;
    for (const Fault& f : options.faults) {
      if (!active(f, t, sc.dt)) continue;
      dropout = dropout || f.kind == "dropout";
      stuck = stuck || f.kind == "stuck";
      half = half || f.kind == "actuator-half";
      cut = cut || f.kind == "budget-cut";
      payload = payload || f.kind == "payload";
      if (f.kind == "spikes") spike = true;
    }
    Eigen::VectorXd measured = x;
    if (noise > 0.0) {
      for (Eigen::Index i = 0; i < measured.size(); ++i) measured(i) *= 1.0 + noise * normal(rng);
    }
    if (spike) {
      for (Eigen::Index i = 0; i < measured.size(); ++i) measured(i) += spike_sigma(i) * normal(rng);
    }
    if (stuck) {
      if (stuck_value.size() == 0) stuck_value = measured;
      measured = stuck_value;
    } else {
      stuck_value.resize(0);
    }
    if (dropout) measured.setConstant(kNaN);
    if (cut != budget_cut) {
      // In deterministic mode the iteration cap is the budget.
      controller->set_budget_us(cut ? 0.1 * budget_us : budget_us);
      if (options.deterministic && options.max_iterations > 0) {
        controller->set_max_iterations(cut ? std::max(1, options.max_iterations / 10) : options.max_iterations);
      }
      budget_cut = cut;
    }
    const Eigen::MatrixXd window = options.preview ? sc.reference_window(t, horizon)
                                                   : Eigen::MatrixXd(sc.reference_at(t).replicate(1, horizon + 1));
    const double cpu_before = thread_cpu_us();
    const ControllerOutput out = controller->step(measured, window);
    const double cpu_used = thread_cpu_us() - cpu_before;
    TrajectoryRow row;
    row.t = t;
    row.x = x;
    row.reference = sc.reference_at(t);
    row.input = out.input;
    row.gains = out.gains;
    row.measured = measured;
    row.estimate = out.estimate.size() ? out.estimate : measured;
    row.model_bias = out.model_bias.size() ? out.model_bias : Eigen::VectorXd::Constant(x.size(), kNaN);
    row.cost = out.cost;
    row.iterations = out.iterations;
    row.compute_us = out.compute_us;
    row.cpu_us = cpu_used;
    row.status = out.status;
    result.rows.push_back(row);
    Eigen::VectorXd applied = out.input;
    if (half) {
      const Eigen::VectorXd centre = 0.5 * (sc.input_lower + sc.input_upper);
      const Eigen::VectorXd reach = 0.25 * (sc.input_upper - sc.input_lower);
      applied = applied.cwiseMax(centre - reach).cwiseMin(centre + reach);
    }
    if (frozen) applied.array() += sc.disturbance;  // load disturbance on the plant input
    std::size_t changed = 0;  // the changes in effect at t
    while (changed < changes.size() && changes[changed].time <= t + 1e-9) ++changed;
    x = (payload ? parts.changed_plant : parts.plants[changed]).advance(x, applied, sc.dt);
  }
  TrajectoryRow end;
  end.t = steps * sc.dt;
  end.x = x;
  end.reference = sc.reference_at(end.t);
  end.input = Eigen::VectorXd::Constant(sc.input_size(), kNaN);
  end.gains = Eigen::VectorXd::Constant(static_cast<Eigen::Index>(result.gain_names.size()), kNaN);
  end.measured = end.estimate = end.model_bias = Eigen::VectorXd::Constant(x.size(), kNaN);
  end.cost = kNaN;
  end.compute_us = kNaN;
  end.cpu_us = kNaN;
  end.status = "-";
  result.rows.push_back(end);
  result.metrics = compute_metrics(sc, result.rows);
  if (!options.faults.empty()) {
    RunOptions nominal = options;
    nominal.faults.clear();
    result.metrics.faults = compute_fault_metrics(sc, result.rows, run_scenario(sc, nominal).rows, options.faults);
  }
  result.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return result;
}

}  // namespace pinnpid::scenarios
