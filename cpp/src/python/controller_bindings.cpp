// Python bindings of the controller (pinnpid.AdaptivePid) and of the scenario runner
// (pinnpid.run_scenario), so that a notebook can drive everything without the CLI. A weight file
// with the layer sizes of a built-in plant's committed model runs on its fixed-size network
// (builtin_plants.hpp); any other that fits CapacityMlp's capacity (n <= 8 states, m <= 4
// inputs, widths <= 128, <= 6 hidden layers) on the runtime-sized one. Settings are a dict whose
// keys are AdaptivePidSettings' fields (enums by lower-case name).
#include "controller_bindings.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "builtin_plants.hpp"
#include "closed_loop.hpp"
#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/capacity_mlp.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"
#include "scenario.hpp"

namespace py = pybind11;

namespace {

using Vector = Eigen::VectorXd;

Vector vector_from(const py::handle& value, Eigen::Index size, const std::string& key) {
  const auto a = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(value);
  if (a.ndim() != 1 || (size >= 0 && a.shape(0) != size)) {
    throw py::value_error("settings['" + key + "']: expected a 1-D array of length " + std::to_string(size));
  }
  return Eigen::Map<const Vector>(a.data(), a.shape(0));
}

template <class Enum>
Enum enum_from(const py::handle& value, const std::string& key, std::initializer_list<std::pair<const char*, Enum>> names) {
  const std::string name = py::cast<std::string>(value);
  std::string known;
  for (const auto& [text, e] : names) {
    if (name == text) return e;
    known += (known.empty() ? "" : ", ") + std::string(text);
  }
  throw py::value_error("settings['" + key + "']: unknown value '" + name + "' (" + known + ")");
}

// Type-erased controller: one implementation per (network, constraint).
class ControllerHandle {
 public:
  virtual ~ControllerHandle() = default;
  virtual py::dict step(const Vector& x, const Eigen::MatrixXd& reference) = 0;
  virtual std::pair<double, Vector> cost(const Vector& x, const Eigen::MatrixXd& reference, const Vector& parameters,
                                         double rho) = 0;
  virtual Vector parameters() const = 0;
  virtual int parameter_count() const = 0;
  virtual int gain_count() const = 0;
  virtual int horizon() const = 0;
  virtual Vector integral_error() const = 0;
  virtual void reset() = 0;
  virtual void calibrate(const Vector& x, const Eigen::MatrixXd& reference) = 0;
  virtual void freeze_gains(bool frozen) = 0;
  virtual void set_gains(const Vector& gains, bool adapt) = 0;
  virtual void set_feedforward(const Vector& feedforward) = 0;
  virtual void set_manual(const Vector& input) = 0;
  virtual void set_automatic() = 0;
  virtual int state_size() const = 0;
  virtual int input_size() const = 0;
};

template <class Net, class Constraint>
class ControllerImpl final : public ControllerHandle {
 public:
  using Controller = pinnpid::AdaptivePid<Net, 20, Constraint>;
  using Settings = typename Controller::Settings;

  ControllerImpl(const pinnpid::MlpWeights& weights, const py::dict& options, const Constraint& constraint = Constraint())
      : model_(std::make_unique<pinnpid::PinnModel<Net>>(pinnpid::PinnModel<Net>::from_weights(weights))),
        n_(model_->state_size()),
        m_(model_->input_size()) {
    Settings s = model_->default_settings();
    for (const auto& [key_handle, value] : options) {
      const std::string key = py::cast<std::string>(key_handle);
      apply(s, key, value);
    }
    try {
      model_->check_fits(s);
    } catch (const std::invalid_argument& e) {
      throw py::value_error(e.what());
    }
    controller_ = std::make_unique<Controller>(model_->net, s, constraint);
  }

  py::dict step(const Vector& x, const Eigen::MatrixXd& reference) override {
    check(x, reference);
    const typename Controller::State state = x;
    const auto& r = controller_->step(state, reference);
    py::dict out;
    out["input"] = Vector(r.input);
    out["gains"] = Vector(r.gains);
    const int h = r.horizon;
    out["predicted_states"] = Eigen::MatrixXd(r.predicted_states.leftCols(h + 1).transpose());
    out["predicted_inputs"] = Eigen::MatrixXd(r.predicted_inputs.leftCols(h).transpose());
    out["disturbance"] = Vector(r.disturbance);
    out["model_bias"] = Vector(r.model_bias);
    out["model_distrusted"] = r.model_distrusted;
    out["horizon"] = h;
    out["cost"] = static_cast<double>(r.cost);
    out["iterations"] = r.iterations;
    out["compute_us"] = r.compute_us;
    out["status"] = pinnpid::to_string(r.status);
    out["termination"] = pinnpid::to_string(r.termination);
    py::list faults;
    for (int s = 0; s < pinnpid::kStepStatusCount; ++s) {
      if (r.faults & (1u << s)) faults.append(pinnpid::to_string(static_cast<pinnpid::StepStatus>(s)));
    }
    out["faults"] = faults;
    return out;
  }

  std::pair<double, Vector> cost(const Vector& x, const Eigen::MatrixXd& reference, const Vector& parameters,
                                 double rho) override {
    check(x, reference);
    if (parameters.size() != controller_->parameter_count()) {
      throw py::value_error("parameters: expected " + std::to_string(controller_->parameter_count()) + " values, got " +
                            std::to_string(parameters.size()));
    }
    Vector gradient(parameters.size());
    const typename Controller::State state = x;
    const double c = controller_->cost(state, reference, parameters.data(), gradient.data(), rho);
    return {c, gradient};
  }
  Vector parameters() const override { return controller_->parameters(); }
  int parameter_count() const override { return controller_->parameter_count(); }
  int gain_count() const override { return controller_->gain_count(); }
  int horizon() const override { return controller_->horizon(); }
  Vector integral_error() const override { return controller_->integral_error(); }
  void reset() override { controller_->reset(); }
  void calibrate(const Vector& x, const Eigen::MatrixXd& reference) override {
    check(x, reference);
    const typename Controller::State state = x;
    controller_->calibrate(state, reference);
  }
  void freeze_gains(bool frozen) override { controller_->freeze_gains(frozen); }
  void set_gains(const Vector& gains, bool adapt) override {
    if (gains.size() != controller_->gain_count()) {
      throw py::value_error("set_gains: expected " + std::to_string(controller_->gain_count()) + " gains");
    }
    typename Controller::GainVector g = gains;
    if (!controller_->set_gains(g, adapt)) {
      throw py::value_error("set_gains: the gains must be finite and satisfy the gain constraint");
    }
  }
  void set_feedforward(const Vector& feedforward) override {
    if (feedforward.size() != m_ || !controller_->set_feedforward(feedforward)) {
      throw py::value_error("set_feedforward: expected " + std::to_string(m_) + " finite values");
    }
  }
  void set_manual(const Vector& input) override {
    if (input.size() != m_) throw py::value_error("set_manual: expected " + std::to_string(m_) + " values");
    controller_->set_manual(input);
  }
  void set_automatic() override { controller_->set_automatic(); }
  int state_size() const override { return n_; }
  int input_size() const override { return m_; }

 private:
  void check(const Vector& x, const Eigen::MatrixXd& reference) const {
    if (x.size() != n_) throw py::value_error("x: expected length " + std::to_string(n_));
    if (reference.rows() != n_ || reference.cols() < 1) {
      throw py::value_error("reference: expected shape (" + std::to_string(n_) + ",) or (" + std::to_string(n_) + ", k)");
    }
  }

  void apply(Settings& s, const std::string& key, const py::handle& v) const {
    using namespace pinnpid;
    const auto real = [&] { return py::cast<double>(v); };
    if (key == "horizon") s.horizon = py::cast<int>(v);
    else if (key == "dt") s.dt = real();
    else if (key == "state_weight") s.state_weight = vector_from(v, n_, key);
    else if (key == "input_weight") s.input_weight = vector_from(v, m_, key);
    else if (key == "terminal_weight") s.terminal_weight = vector_from(v, n_, key);
    else if (key == "regularization_weight") s.regularization_weight = real();
    else if (key == "gain_regularization_scale") s.gain_regularization_scale = vector_from(v, -1, key);
    else if (key == "reference_init") s.reference_init = vector_from(v, n_, key);
    else if (key == "input_rate_weight") s.input_rate_weight = vector_from(v, m_, key);
    else if (key == "gain_smoothness_weight") s.gain_smoothness_weight = real();
    else if (key == "gain_regularization") {
      s.gain_regularization = enum_from<GainRegularization>(
          v, key, {{"towards_zero", GainRegularization::kTowardsZero},
                   {"towards_initial_gains", GainRegularization::kTowardsInitialGains},
                   {"towards_last_gains", GainRegularization::kTowardsLastGains},
                   {"towards_initial_proportional_derivative",
                    GainRegularization::kTowardsInitialProportionalDerivative}});
    }
    else if (key == "gain_structure") {
      s.gain_structure = enum_from<GainStructure>(v, key, {{"per_coordinate", GainStructure::kPerCoordinate},
                                                           {"full_matrix", GainStructure::kFullMatrix}});
    } else if (key == "derivative_signal") {
      s.derivative_signal = enum_from<DerivativeSignal>(v, key, {{"error_difference", DerivativeSignal::kErrorDifference},
                                                                 {"velocity_error", DerivativeSignal::kVelocityError}});
    } else if (key == "gain_schedule") {
      s.gain_schedule = enum_from<GainSchedule>(v, key, {{"held", GainSchedule::kHeld},
                                                         {"per_step", GainSchedule::kPerStep},
                                                         {"one_step_ahead", GainSchedule::kOneStepAhead}});
    } else if (key == "quadrature") {
      s.quadrature = enum_from<Quadrature>(v, key, {{"trapezoid", Quadrature::kTrapezoid}, {"simpson", Quadrature::kSimpson}});
    } else if (key == "saturation") {
      s.saturation = enum_from<InputSaturation>(v, key, {{"hard", InputSaturation::kHard}, {"smooth", InputSaturation::kSmooth}});
    } else if (key == "saturation_width") s.saturation_width = real();
    else if (key == "input_lower") s.input_box.lower = vector_from(v, m_, key);
    else if (key == "input_upper") s.input_box.upper = vector_from(v, m_, key);
    else if (key == "gain_lower") s.gain_lower = vector_from(v, -1, key);
    else if (key == "gain_upper") s.gain_upper = vector_from(v, -1, key);
    else if (key == "initial_gains") s.initial_gains = vector_from(v, -1, key);
    else if (key == "fallback_gains") s.fallback_gains = vector_from(v, -1, key);
    else if (key == "initial_input") s.initial_input = vector_from(v, m_, key);
    else if (key == "state_lower") s.state_domain.lower = vector_from(v, n_, key);
    else if (key == "state_upper") s.state_domain.upper = vector_from(v, n_, key);
    else if (key == "domain_margin") s.domain_margin = real();
    else if (key == "anti_windup") s.anti_windup = py::cast<bool>(v);
    else if (key == "integral_lower") s.integral_lower = vector_from(v, n_, key);
    else if (key == "integral_upper") s.integral_upper = vector_from(v, n_, key);
    else if (key == "anti_windup_strategy") {
      s.anti_windup_strategy = enum_from<AntiWindupStrategy>(
          v, key, {{"conditional_integration", AntiWindupStrategy::kConditionalIntegration},
                   {"back_calculation", AntiWindupStrategy::kBackCalculation}});
    }
    else if (key == "integral_form") {
      s.integral_form = enum_from<IntegralForm>(
          v, key, {{"error_integral", IntegralForm::kErrorIntegral}, {"gain_weighted", IntegralForm::kGainWeighted}});
    }
    else if (key == "tracking_time_constant") s.tracking_time_constant = real();
    else if (key == "error_deadband") s.error_deadband = vector_from(v, n_, key);
    else if (key == "error_penalty_width") s.error_penalty_width = vector_from(v, n_, key);
    else if (key == "input_rate_limit") s.input_rate_limit = vector_from(v, m_, key);
    else if (key == "optimiser") {
      s.optimiser = enum_from<Optimiser>(v, key, {{"adam", Optimiser::kAdam}, {"lbfgs", Optimiser::kLbfgs}});
    }
    else if (key == "lbfgs_history") s.lbfgs.history = py::cast<int>(v);
    else if (key == "lbfgs_sufficient_decrease") s.lbfgs.sufficient_decrease = real();
    else if (key == "lbfgs_first_step") s.lbfgs.first_step = real();
    else if (key == "lbfgs_max_backtracks") s.lbfgs.max_backtracks = py::cast<int>(v);
    else if (key == "adam_learning_rate") s.adam.learning_rate = real();
    else if (key == "adam_beta1") s.adam.beta1 = real();
    else if (key == "adam_beta2") s.adam.beta2 = real();
    else if (key == "adam_epsilon") s.adam.epsilon = real();
    else if (key == "adam_reset_moments") s.adam.reset_moments_each_step = py::cast<bool>(v);
    else if (key == "barrier_rho_start") s.barrier.rho_start = real();
    else if (key == "barrier_rho_end") s.barrier.rho_end = real();
    else if (key == "barrier_iterations") s.barrier.iterations = py::cast<int>(v);
    else if (key == "max_iterations") s.max_iterations = py::cast<int>(v);
    else if (key == "gain_tolerance") s.gain_tolerance = real();
    else if (key == "budget_us") s.budget_us = real();
    else if (key == "budget_margin") s.budget_margin = real();
    else if (key == "deterministic") s.deterministic = py::cast<bool>(v);
    else if (key == "innovation_limit") s.innovation_limit = real();
    else if (key == "estimator") s.estimator.enabled = py::cast<bool>(v);
    else if (key == "estimator_state_gain") s.estimator.state_gain = vector_from(v, n_, key);
    else if (key == "estimator_disturbance_gain") s.estimator.disturbance_gain = vector_from(v, n_, key);
    else if (key == "estimator_model_bias_gain") s.estimator.model_bias_gain = vector_from(v, n_, key);
    else if (key == "estimator_model_bias_from_measurements") s.estimator.model_bias_from_measurements = py::cast<bool>(v);
    else if (key == "estimator_model_bias_fast_gain") s.estimator.model_bias_fast_gain = vector_from(v, n_, key);
    else if (key == "estimator_model_bias_jump") s.estimator.model_bias_jump = real();
    else if (key == "estimator_model_bias_jump_needs_flag") s.estimator.model_bias_jump_needs_flag = py::cast<bool>(v);
    else if (key == "estimator_model_bias_clipped") s.estimator.model_bias_clipped = py::cast<bool>(v);
    else if (key == "estimator_model_bias_running_mean") s.estimator.model_bias_running_mean = py::cast<bool>(v);
    else if (key == "estimator_estimate_restart") s.estimator.estimate_restart = py::cast<bool>(v);
    else if (key == "estimator_model_distrust_share") s.estimator.model_distrust_share = real();
    else if (key == "estimator_model_distrust_steps") s.estimator.model_distrust_steps = py::cast<int>(v);
    else if (key == "setpoint_weight") s.setpoint_weight = vector_from(v, n_, key);
    else if (key == "derivative_setpoint_weight") s.derivative_setpoint_weight = vector_from(v, n_, key);
    else if (key == "derivative_filter_time") s.derivative_filter_time = real();
    else if (key == "angle_wraparound") {
      const auto flags = py::cast<std::vector<bool>>(v);
      if (static_cast<int>(flags.size()) != n_) throw py::value_error("angle_wraparound: expected " + std::to_string(n_) + " flags");
      for (int i = 0; i < n_; ++i) s.angle_wraparound(i) = flags[static_cast<std::size_t>(i)];
    }
    else throw py::value_error("settings: unknown key '" + key + "'");
  }

  std::unique_ptr<pinnpid::PinnModel<Net>> model_;  // outlives controller_, which points into it
  int n_, m_;
  std::unique_ptr<Controller> controller_;
};

// `barrier`: the Routh-Hurwitz barrier of the user's second-order plant, or none.
std::unique_ptr<ControllerHandle> make_handle(const std::string& path, const py::dict& settings,
                                              const std::optional<pinnpid::SecondOrderRouthHurwitz>& barrier) {
  const pinnpid::MlpWeights weights = pinnpid::read_weight_file(path);
  const bool rh = barrier.has_value();
  using RuntimeNet = pinnpid::CapacityMlp<double>;
  // The compiled fixed-size network of the built-in plant whose committed architecture this is.
  std::unique_ptr<ControllerHandle> handle;
  pinnpid::scenarios::for_each_plant([&](auto registration) {
    using Net = pinnpid::scenarios::FixedNet<decltype(registration)>;
    if (handle || weights.layer_sizes != Net::layer_sizes()) return;
    if (!rh) {
      handle = std::make_unique<ControllerImpl<Net, pinnpid::NoGainConstraint>>(weights, settings);
      return;
    }
    using PlantConstraint = decltype(decltype(registration)::stability_constraint());
    if constexpr (std::is_same_v<PlantConstraint, pinnpid::SecondOrderRouthHurwitz>) {
      handle = std::make_unique<ControllerImpl<Net, pinnpid::SecondOrderRouthHurwitz>>(weights, settings, *barrier);
    }
    // Otherwise the runtime network below carries the barrier (and refuses it where it cannot apply).
  });
  if (handle) return handle;
  if (rh) return std::make_unique<ControllerImpl<RuntimeNet, pinnpid::SecondOrderRouthHurwitz>>(weights, settings, *barrier);
  return std::make_unique<ControllerImpl<RuntimeNet, pinnpid::NoGainConstraint>>(weights, settings);
}

// (n,) -> one column; (n, k) -> k columns.
Eigen::MatrixXd reference_columns(const py::array_t<double, py::array::c_style | py::array::forcecast>& a) {
  if (a.ndim() == 1) return Eigen::Map<const Vector>(a.data(), a.shape(0));
  if (a.ndim() == 2) {
    using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    return Eigen::Map<const RowMatrix>(a.data(), a.shape(0), a.shape(1));
  }
  throw py::value_error("reference: expected a 1-D or 2-D array");
}

// {name: value, ...} -> named plant parameters (checked against the plant when the run starts).
std::vector<std::pair<std::string, double>> named_numbers(const py::handle& value, const std::string& key) {
  std::vector<std::pair<std::string, double>> out;
  for (const auto& [name, number] : py::cast<py::dict>(value)) {
    out.emplace_back(py::cast<std::string>(name), py::cast<double>(number));
  }
  if (out.empty()) throw py::value_error("run_scenario: " + key + " is empty");
  return out;
}

py::dict run_scenario_binding(const std::string& name, const std::string& controller, const py::kwargs& overrides) {
  using namespace pinnpid::scenarios;
  RunOptions options;
  options.controller = controller;
  for (const auto& [key_handle, value] : overrides) {
    const std::string key = py::cast<std::string>(key_handle);
    if (key == "model") options.model_path = py::cast<std::string>(value);
    else if (key == "preset") options.preset = py::cast<std::string>(value);
    else if (key == "x0") options.x0 = vector_from(value, -1, key);
    else if (key == "budget_us") options.budget_us = py::cast<double>(value);
    else if (key == "max_iterations") options.max_iterations = py::cast<int>(value);
    else if (key == "noise") options.noise = py::cast<double>(value);
    else if (key == "seed") options.seed = py::cast<std::uint64_t>(value);
    else if (key == "deterministic") options.deterministic = py::cast<bool>(value);
    else if (key == "scalar") options.scalar = py::cast<std::string>(value);
    else if (key == "gain_schedule") options.gain_schedule = py::cast<std::string>(value);
    else if (key == "derivative") options.derivative = py::cast<std::string>(value);
    else if (key == "quadrature") options.quadrature = py::cast<std::string>(value);
    else if (key == "horizon") options.horizon = py::cast<int>(value);
    else if (key == "preview") options.preview = py::cast<bool>(value);
    else if (key == "mu") options.regularization = py::cast<double>(value);
    else if (key == "mu_scale") options.mu_scale = py::cast<std::string>(value);
    else if (key == "input_rate") options.input_rate_weight = py::cast<double>(value);
    else if (key == "relative_input_rate") options.relative_input_rate = py::cast<double>(value);
    else if (key == "gain_centre") options.gain_centre = py::cast<std::string>(value);
    else if (key == "fallback_gains") options.fallback_gains = py::cast<std::string>(value);
    else if (key == "gain_smoothness") options.gain_smoothness = py::cast<double>(value);
    else if (key == "learning_rate") options.learning_rate = py::cast<double>(value);
    else if (key == "carry_adam_moments") options.carry_adam_moments = py::cast<bool>(value);
    else if (key == "optimiser") options.optimiser = py::cast<std::string>(value);
    else if (key == "derivative_filter") options.derivative_filter = py::cast<double>(value);
    else if (key == "setpoint_weights") {
      const Eigen::VectorXd bc = vector_from(value, 2, key);
      options.setpoint_weight = bc(0);
      options.derivative_setpoint_weight = bc(1);
    }
    else if (key == "anti_windup") options.anti_windup = py::cast<std::string>(value);
    else if (key == "integral_form") options.integral_form = py::cast<std::string>(value);
    else if (key == "tracking_time_constant") options.tracking_time_constant = py::cast<double>(value);
    else if (key == "input_rate_limit") options.input_rate_limit = py::cast<double>(value);
    else if (key == "error_deadband") options.error_deadband = py::cast<double>(value);
    else if (key == "error_penalty_width") options.error_penalty_width = py::cast<double>(value);
    else if (key == "error_weight") options.error_weight = py::cast<double>(value);
    else if (key == "terminal_weight") options.terminal_weight = py::cast<double>(value);
    else if (key == "input_weight") options.input_weight = py::cast<double>(value);
    else if (key == "gains") options.gains = vector_from(value, -1, key);
    else if (key == "faults") {
      for (const auto& text : py::cast<std::vector<std::string>>(value)) options.faults.push_back(parse_fault(text));
    } else if (key == "plant_parameters") {
      options.plant_parameters = named_numbers(value, key);
    } else if (key == "plant_changes") {
      // [(time, {name: value, ...}), ...]
      for (const auto& item : py::cast<py::list>(value)) {
        const auto pair = py::cast<py::tuple>(item);
        if (pair.size() != 2) throw py::value_error("run_scenario: plant_changes takes (time, {name: value}) pairs");
        options.plant_changes.push_back({py::cast<double>(pair[0]), named_numbers(pair[1], key)});
      }
    }
    else if (key == "barrier") {
      const auto rho = py::cast<std::pair<double, double>>(value);
      options.barrier_rho_start = rho.first;
      options.barrier_rho_end = rho.second;
    } else if (key == "estimator") {
      set_estimator_gains(options, py::cast<std::vector<double>>(value), "run_scenario: estimator");
    } else if (key == "bias_from_measurements") {
      options.estimator_bias_from_measurements = py::cast<bool>(value);
    } else if (key == "model_distrust") {
      options.estimator_model_distrust_share = py::cast<double>(value);
    } else if (key == "bias_clip") {
      options.estimator_bias_clipped = py::cast<bool>(value);
    } else if (key == "bias_jump_needs_flag") {
      options.estimator_bias_jump_needs_flag = py::cast<bool>(value);
    } else if (key == "bias_restart") {
      options.estimator_bias_restart = py::cast<std::string>(value);
    } else if (key == "bias_jump") {
      options.estimator_model_bias_jump = py::cast<double>(value);
      if (!(options.estimator_model_bias_jump > 0.0)) throw py::value_error("run_scenario: bias_jump must be positive");
    } else throw py::value_error("run_scenario: unknown option '" + key + "'");
  }
  const Scenario& scenario = find_scenario(name);
  if (options.model_path.empty()) {
    // The package's copy of the committed model (pinnpid/models/, installed or linked by the build).
    options.model_path = py::cast<std::string>(
        py::module_::import("pinnpid").attr("BUILTIN_PLANTS")[py::str(scenario.plant)]["model"]);
  }
  RunResult result;
  {
    py::gil_scoped_release release;
    result = run_scenario(scenario, options);
  }
  const auto rows = static_cast<Eigen::Index>(result.rows.size());
  const auto n = result.rows.front().x.size();
  const auto m = result.rows.front().input.size();
  const auto p = static_cast<Eigen::Index>(result.gain_names.size());
  Vector t(rows), cost(rows), compute(rows);
  Eigen::MatrixXd x(rows, n), reference(rows, n), input(rows, m), gains(rows, p);
  Eigen::MatrixXd measured(rows, n), estimate(rows, n), model_bias(rows, n);
  std::vector<int> iterations;
  std::vector<std::string> status;
  for (Eigen::Index k = 0; k < rows; ++k) {
    const TrajectoryRow& row = result.rows[static_cast<std::size_t>(k)];
    t(k) = row.t;
    x.row(k) = row.x.transpose();
    reference.row(k) = row.reference.transpose();
    input.row(k) = row.input.transpose();
    measured.row(k) = row.measured.transpose();
    estimate.row(k) = row.estimate.transpose();
    model_bias.row(k) = row.model_bias.transpose();
    for (Eigen::Index i = 0; i < p; ++i) gains(k, i) = i < row.gains.size() ? row.gains(i) : std::nan("");
    cost(k) = row.cost;
    compute(k) = row.compute_us;
    iterations.push_back(row.iterations);
    status.push_back(row.status);
  }
  py::dict out;
  out["t"] = t;
  out["x"] = x;
  out["reference"] = reference;
  out["input"] = input;
  out["gains"] = gains;
  out["measured"] = measured;
  out["estimate"] = estimate;
  out["model_bias"] = model_bias;
  out["gain_names"] = result.gain_names;
  out["cost"] = cost;
  out["iterations"] = iterations;
  out["compute_us"] = compute;
  out["status"] = status;
  out["metrics"] = py::module_::import("json").attr("loads")(metrics_json(result));
  return out;
}

}  // namespace

void bind_controller(py::module_& mod) {
  py::class_<pinnpid::SecondOrderRouthHurwitz>(
      mod, "SecondOrderRouthHurwitz",
      "Routh-Hurwitz barrier of a single-input plant M z'' + D z' + K z = u under PID: "
      "g = (Kd + D)(Kp + K) - M Ki > 0 (pinnpid/gain_constraint.hpp).")
      .def(py::init([](double mass, double damping, double stiffness) {
             pinnpid::SecondOrderRouthHurwitz c(mass, damping, stiffness);
             if (const char* problem = c.problem(3)) throw py::value_error(problem);
             return c;
           }),
           py::arg("mass"), py::arg("damping"), py::arg("stiffness"))
      .def_readonly("mass", &pinnpid::SecondOrderRouthHurwitz::mass)
      .def_readonly("damping", &pinnpid::SecondOrderRouthHurwitz::damping)
      .def_readonly("stiffness", &pinnpid::SecondOrderRouthHurwitz::stiffness)
      .def("__call__",
           [](const pinnpid::SecondOrderRouthHurwitz& c, const Vector& gains) {
             if (gains.size() != 3) throw py::value_error("gains: expected [Kp, Ki, Kd]");
             return c.value(gains.data(), 3);
           },
           py::arg("gains"), "g(F) at gains [Kp, Ki, Kd].")
      .def("__repr__", [](const pinnpid::SecondOrderRouthHurwitz& c) {
        return "SecondOrderRouthHurwitz(mass=" + py::repr(py::float_(c.mass)).cast<std::string>() +
               ", damping=" + py::repr(py::float_(c.damping)).cast<std::string>() +
               ", stiffness=" + py::repr(py::float_(c.stiffness)).cast<std::string>() + ")";
      });
  py::class_<ControllerHandle>(mod, "AdaptivePid",
                               "The C++ AdaptivePid controller on a PINN weight file (double precision; any model within n <= 8 "
                               "states, m <= 4 inputs, hidden widths <= 128, <= 6 hidden layers).")
      .def(py::init(&make_handle), py::arg("model_path"), py::arg("settings") = py::dict(),
           py::arg("constraint") = py::none(),
           "settings: AdaptivePidSettings fields by name (gain_lower and gain_upper are required); "
           "constraint: None or a SecondOrderRouthHurwitz(mass, damping, stiffness) of the plant "
           "(a built-in plant's: BUILTIN_PLANTS[name]['stability_constraint']).")
      .def(
          "step",
          [](ControllerHandle& c, const Vector& x, const py::array_t<double, py::array::c_style | py::array::forcecast>& ref) {
            return c.step(x, reference_columns(ref));
          },
          py::arg("x"), py::arg("reference"), "One control step; returns a dict of the StepResult fields.")
      .def(
          "cost",
          [](ControllerHandle& c, const Vector& x, const py::array_t<double, py::array::c_style | py::array::forcecast>& ref,
             const Vector& parameters, double rho) { return c.cost(x, reference_columns(ref), parameters, rho); },
          py::arg("x"), py::arg("reference"), py::arg("parameters"), py::arg("rho") = 1.0,
          "(cost, gradient) of the horizon problem at `parameters` for the controller's current state.")
      .def_property_readonly("parameters", &ControllerHandle::parameters)
      .def_property_readonly("parameter_count", &ControllerHandle::parameter_count)
      .def_property_readonly("gain_count", &ControllerHandle::gain_count)
      .def_property_readonly("horizon", &ControllerHandle::horizon)
      .def_property_readonly("state_size", &ControllerHandle::state_size)
      .def_property_readonly("input_size", &ControllerHandle::input_size)
      .def_property_readonly("integral_error", &ControllerHandle::integral_error)
      .def("reset", &ControllerHandle::reset)
      .def(
          "calibrate",
          [](ControllerHandle& c, const Vector& x, const py::array_t<double, py::array::c_style | py::array::forcecast>& ref) {
            c.calibrate(x, reference_columns(ref));
          },
          py::arg("x"), py::arg("reference"))
      .def("freeze_gains", &ControllerHandle::freeze_gains, py::arg("frozen"))
      .def("set_gains", &ControllerHandle::set_gains, py::arg("gains"), py::arg("adapt"),
           "Externally supplied gains: applied as they are (adapt=False) or the next warm start.")
      .def("set_feedforward", &ControllerHandle::set_feedforward, py::arg("feedforward"),
           "Feed-forward input added to the PID output, in the rollout and the applied law.")
      .def("set_manual", &ControllerHandle::set_manual, py::arg("input"),
           "Manual mode: apply `input`; the integral tracks it for a bumpless return.")
      .def("set_automatic", &ControllerHandle::set_automatic, "Back to automatic.");

  mod.def(
      "parse_plant_parameters",
      [](const std::string& text) {
        py::dict out;
        for (const auto& [name, value] : pinnpid::scenarios::parse_plant_parameters(text)) out[py::str(name)] = value;
        return out;
      },
      py::arg("text"),
      "'NAME=VALUE[,NAME=VALUE...]' -> {NAME: VALUE}, as pinnpid-sim --plant-parameters reads it; ValueError "
      "naming the item that is not of that form.");
  mod.def("run_scenario", &run_scenario_binding, py::arg("name"), py::arg("controller") = "adaptive",
          "Run a pinnpid-sim scenario; returns its trajectory as arrays (t, x, reference, input, gains; measured: what the controller was given, estimate: the state it acted on, model_bias: the adaptive controller's estimated model bias, 0 for the fixed PIDs, NaN for the MPCs) and its metrics (dict). Keyword "
          "overrides: model, x0, budget_us, max_iterations, noise, seed, deterministic, scalar ('double' or 'float': the PID controller's arithmetic), gain_schedule, "
          "derivative, quadrature, horizon, preview, mu, mu_scale ('one' or 'box': each gain in Theta by the largest magnitude of its gain box), preset ('offset-free', the default, or 'paper'), input_rate, relative_input_rate, gain_centre, fallback_gains ('fixed' or 'held': the gains out of the model's domain), gain_smoothness, learning_rate, carry_adam_moments, optimiser ('adam' or 'lbfgs'), "
          "derivative_filter, setpoint_weights ((b, c) on the controlled coordinates), anti_windup, integral_form ('error' or 'gain-weighted': the integral of Ki e), tracking_time_constant, input_rate_limit, error_deadband, error_penalty_width (x each controlled coordinate's box half-width), error_weight (x Q and Q_T), terminal_weight (x Q), input_weight (x R), gains, barrier, "
          "estimator ((L, LD[, LW[, LF]])), bias_from_measurements, bias_jump, bias_jump_needs_flag, bias_restart ('none', 'mean', 'estimate' or 'both': after a jump of the bias, the bias is the running mean of the samples since, and/or the estimate restarts at the measurement), bias_clip, model_distrust (the estimator acts on the measurement while the monitor flags more than this share of the steps; 0: off), faults (['KIND@START+STEPS', ...]), plant_parameters ({name: value}: the simulated plant, "
          "which nominal-mpc predicts with), plant_changes ([(time, {name: value}), ...]: the simulated plant "
          "changes from time on, unknown to the controllers).");
  mod.def(
      "scenario_names",
      [] {
        std::vector<std::string> names;
        for (const auto& s : pinnpid::scenarios::all_scenarios()) names.push_back(s.name);
        return names;
      },
      "Names of the scenarios run_scenario knows.");
  mod.def(
      "scenario_info",
      [](const std::string& name) {
        const auto& s = pinnpid::scenarios::find_scenario(name);
        py::dict info;
        info["name"] = s.name;
        info["description"] = s.description;
        info["plant"] = s.plant;
        info["dt"] = s.dt;
        info["duration"] = s.duration;
        info["x0"] = Vector(s.x0);
        info["controlled"] = s.controlled;
        info["gain_names"] = s.gain_names;
        info["fixed_gains"] = Vector(s.fixed_gains);
        info["tuned_gains"] = Vector(s.tuned_gains);
        info["tuned_on"] = s.tuned_on;
        info["noise"] = s.noise;
        info["stability_constraint"] = s.stability_constraint;
        info["control_bars"] = s.control_bars;
        std::vector<Vector> starts(s.bar_initial_states.begin(), s.bar_initial_states.end());
        info["bar_initial_states"] = starts;
        py::list changes;
        for (const auto& change : s.plant_changes) {
          py::dict parameters;
          for (const auto& [parameter, value] : change.parameters) parameters[py::str(parameter)] = value;
          changes.append(py::make_tuple(change.time, parameters));
        }
        info["plant_changes"] = changes;
        return info;
      },
      py::arg("name"),
      "A scenario's definition (its registration's fields that the tools use): plant, dt, duration, x0, "
      "controlled, gain names, fixed and tuned gains (tuned_on: the scenario they were tuned on), noise, "
      "whether the barrier is on, the control-quality bars' cases, and its plant changes [(time, {name: value})].");
}
