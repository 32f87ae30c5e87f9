// AdaptivePid: the PINN-based adaptive PID controller of the paper (problem (P6),
// Algorithm 1), for a real-time loop.
//
// Each step() rolls the model out over the horizon from the measured state (or, with
// settings.estimator, from the estimate of an observer on the model) under the PID law,
// evaluates the cost and its gradient with respect to the gains (adjoint sweep over the model
// Jacobians, detail/horizon_problem.hpp), takes Adam steps (or projected L-BFGS steps,
// Optimiser::kLbfgs) projected onto the gain box (and onto g(F) > 0 for a constraint),
// warm-started from the previous step's gains, until the gain change is below tolerance, the
// iteration cap, or the time budget. It returns the input to
// apply for one interval. The controller state (error integral, previous error) then advances
// with the next *measured* state.
//
// Real-time contract of step(), reset() and the cost evaluation: noexcept, no heap allocation,
// no I/O, bounded time (at most max_iterations iterations of fixed cost, and the time budget).
// Everything is sized at construction by the template parameters:
//   Model       a model with the interface of Mlp (Scalar, kInputSize = 1 + n + m,
//               kOutputSize = n, Input, Output, Jacobian, Workspace, forward(z, y, ws),
//               forward_and_jacobian(z, y, J, ws)), input z = [t, x, u]; or one with
//               runtime sizes inside a capacity, as CapacityMlp (kOutputSize = Eigen::Dynamic,
//               kMaxStates, kMaxInputs, state_size(), control_input_size()): then kStateSize
//               and kInputSize are Eigen::Dynamic, state_size() and input_size() the sizes,
//               and every buffer has the capacity's size.
//   MaxHorizon  the largest horizon the controller can be configured with.
//   Constraint  a gain constraint (gain_constraint.hpp), NoGainConstraint by default.
//
// Input handling (StepStatus documents each fallback): the applied input is always finite and
// inside settings.input_box.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>

#include <Eigen/Core>

#include "pinnpid/adaptive_pid_settings.hpp"
#include "pinnpid/detail/duration_history.hpp"
#include "pinnpid/detail/horizon_problem.hpp"
#include "pinnpid/detail/input_saturation.hpp"
#include "pinnpid/detail/interference_reserve.hpp"
#include "pinnpid/detail/model_bias_tracker.hpp"
#include "pinnpid/detail/model_distrust.hpp"
#include "pinnpid/detail/projected_lbfgs.hpp"
#include "pinnpid/gain_constraint.hpp"
#include "pinnpid/mlp_common.hpp"  // PINNPID_HAS_SETUP_API
#include "pinnpid/step_status.hpp"

#if PINNPID_HAS_SETUP_API
#include <stdexcept>
#include <string>
#endif

namespace pinnpid {

template <class Model, int MaxHorizon = 20, class Constraint = NoGainConstraint>
class AdaptivePid {
  using Problem = detail::HorizonProblem<Model, MaxHorizon, Constraint>;

 public:
  using Scalar = typename Model::Scalar;
  // Eigen::Dynamic for a runtime-sized model: then state_size() and input_size() are the sizes
  // and kMaxStateSize, kMaxInputSize their capacity.
  static constexpr int kStateSize = Problem::N;
  static constexpr int kInputSize = Problem::M;
  static constexpr int kMaxStateSize = Problem::kMaxN;
  static constexpr int kMaxInputSize = Problem::kMaxM;
  static constexpr int kMaxHorizon = MaxHorizon;
  static constexpr int kMaxGains = Problem::kMaxGains;
  static constexpr int kMaxParameters = Problem::kMaxParameters;

  using Settings = typename Problem::Settings;
  using State = typename Problem::State;
  using InputVector = typename Problem::InputVector;
  using GainVector = typename Settings::GainVector;
  using StateFlags = typename Settings::StateFlags;
  using ParameterVector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxParameters, 1>;
  static constexpr int kMaxLbfgsHistory = 5;  // LbfgsSettings::history's largest value
  using StateTrajectory = detail::CapacityMatrix<Scalar, kStateSize, MaxHorizon + 1, kMaxStateSize, MaxHorizon + 1>;
  using InputTrajectory = detail::CapacityMatrix<Scalar, kInputSize, MaxHorizon, kMaxInputSize, MaxHorizon>;

  struct StepResult {
    StepResult() : StepResult(kStateSize == Eigen::Dynamic ? 0 : kStateSize, kInputSize == Eigen::Dynamic ? 0 : kInputSize) {}
    StepResult(int n, int m) : state_size_(n), input_size_(m) {}

   private:
    int state_size_;  // first: the members below are sized by them
    int input_size_;

   public:
    InputVector input = InputVector::Zero(input_size_);  // apply for one interval: finite, inside input_box
    GainVector gains;                          // the gains of this step (F order, see GainStructure)
    // Prediction at the returned gains: columns 0..horizon of the states (column 0 the
    // measured state), 0..horizon-1 of the inputs (optimiser saturation). Only the first
    // `horizon` columns are meaningful.
    StateTrajectory predicted_states = StateTrajectory::Zero(state_size_, MaxHorizon + 1);
    InputTrajectory predicted_inputs = InputTrajectory::Zero(input_size_, MaxHorizon);
    int horizon = 0;
    Scalar cost = std::numeric_limits<Scalar>::quiet_NaN();  // (P6) at the returned gains; NaN if skipped
    int iterations = 0;      // optimiser iterations taken (cost-and-gradient evaluations)
    double compute_us = 0.0;  // wall time of step() (0 in deterministic mode)
    StepStatus status = StepStatus::kInvalidSettings;
    Termination termination = Termination::kSkipped;
    std::uint32_t faults = 0;  // status_bit() of every condition that applied
    // The output disturbance d of the state estimator after this step (zero without it); the
    // estimated state is predicted_states.col(0).
    State disturbance = State::Zero(state_size_);
    // The estimator's model bias w after this step (zero without it).
    State model_bias = State::Zero(state_size_);
    // The estimator distrusts the model: the estimate is the measurement
    // (StateEstimatorSettings::model_distrust_share).
    bool model_distrusted = false;

    bool has(StepStatus s) const noexcept { return (faults & status_bit(s)) != 0; }
  };

  // Setup time. `model` must outlive the controller (and its copies: a copy shares the const
  // model and owns everything else, the constraint included). With exceptions enabled
  // an inconsistent `settings` throws std::invalid_argument naming the problem; without, the
  // controller is built inert: settings_error() says why and every step() returns
  // kInvalidSettings with the initial input.
  AdaptivePid(const Model& model, const Settings& settings, const Constraint& constraint = Constraint())
      : model_(&model), settings_(settings) {
    problem_.set_model(model);
    error_ = check(settings_, problem_.n(), problem_.m());
    // Vectors of other sizes cannot be used even for the inert controller's initial input.
    if (error_ && !sized(settings_, problem_.n(), problem_.m())) settings_ = Settings(problem_.n(), problem_.m());
    if (!error_) {
      problem_.configure(settings_, constraint);
      const GainRegularization centre = settings_.gain_regularization;
      const bool integral_free = centre == GainRegularization::kTowardsInitialProportionalDerivative;
      if (centre == GainRegularization::kTowardsInitialGains || integral_free) {
        for (int a = 0; a < gain_count(); ++a) {
          problem_.gain_centre()[a] = integral_free && problem_.integral_gain(a) ? Scalar(0) : initial_gain(a);
        }
      }
    }
    if constexpr (detail::has_constraint_problem<Constraint>::value) {
      if (!error_) error_ = constraint.problem(gain_count());
    }
    if (!error_ && Constraint::kActive && !initial_gains_feasible()) {
      error_ = "the initial gains (initial_gains, or the centre of the gain box) must satisfy the constraint g(F) > 0";
    }
    if (!error_ && Constraint::kActive && settings_.fallback_gains.size() != 0 &&
        !problem_.feasible(settings_.fallback_gains.data())) {
      error_ = "fallback_gains must satisfy the constraint g(F) > 0";
    }
#if PINNPID_HAS_SETUP_API
    if (error_) throw std::invalid_argument(std::string("AdaptivePid settings: ") + error_);
#endif
    reset();
  }

  // nullptr when the settings are consistent, otherwise what is wrong.
  const char* settings_error() const noexcept { return error_; }
  const Settings& settings() const noexcept { return settings_; }
  // n and m (kStateSize and kInputSize for a fixed-size model).
  int state_size() const noexcept { return problem_.n(); }
  int input_size() const noexcept { return problem_.m(); }
  int gain_count() const noexcept { return Problem::gain_count(settings_); }
  // Optimisation variables: gain_count(), times the horizon for GainSchedule::kPerStep.
  int parameter_count() const noexcept { return problem_.parameters(); }
  int horizon() const noexcept { return problem_.horizon(); }

  // Forget the controller state and return to the initial gains (for example before a new run).
  // The iteration-time estimates of the budget and freeze_gains() are kept.
  void reset() noexcept {
    has_previous_ = false;
    has_reference_ = false;
    on_fallback_gains_ = false;
    distrust_.reset();
    gap_ = 1;
    const int n = state_size();
    for (State* x : {&x_previous_, &measured_previous_, &r_previous_, &disturbance_, &integral_, &derivative_,
                     &last_reference_}) {
      x->setZero(n);
    }
    prediction_.setZero(n);
    measured_prediction_.setZero(n);
    problem_.model_bias().setZero(n);
    bias_tracker_.reset(n);
    manual_input_.setZero(input_size());
    input_previous_ = settings_.input_box.clamp(settings_.initial_input);
    output_previous_ = input_previous_;
    const int p = error_ ? 0 : gain_count();
    const int n_parameters = error_ ? 0 : parameter_count();
    parameters_.resize(n_parameters);
    last_good_gains_.resize(p);
    if (p > 0) {
      for (int a = 0; a < p; ++a) last_good_gains_(a) = initial_gain(a);
      for (int k = 0; k < n_parameters / p; ++k) parameters_.segment(k * p, p) = last_good_gains_;
    }
    moment1_.setZero(n_parameters);
    moment2_.setZero(n_parameters);
    adam_step_ = 0;
    lbfgs_.reset(n_parameters, settings_.lbfgs.history, Scalar(settings_.lbfgs.sufficient_decrease),
                 Scalar(settings_.lbfgs.first_step), settings_.lbfgs.max_backtracks);
    for (int a = 0; a < n_parameters; ++a) {
      lbfgs_.lower()(a) = settings_.gain_lower(a % p);
      lbfgs_.upper()(a) = settings_.gain_upper(a % p);
    }
    result_ = StepResult(n, input_size());
    result_.gains = last_good_gains_;
  }

  // Setup-time warm-up: timed steps at (measured, reference), then reset(). They touch every
  // buffer and seed the iteration-time estimates of the budget (reset() keeps them), so that
  // the first real step is not the one that learns how long an iteration takes. The budget
  // does not stop them: 3 steps of up to 9 iterations, so that the estimates hold warm samples
  // only (a cold first iteration, slowed by page faults and cache misses, can be several times
  // a warm one; as the only sample it would refuse every iteration of a small budget). The
  // interrupt reserve starts at zero. Call it before the loop starts; with the clock unset or
  // in deterministic mode it only warms up.
  template <typename Derived>
  void calibrate(const State& measured, const Eigen::MatrixBase<Derived>& reference) noexcept {
    const int iterations = settings_.max_iterations;
    settings_.max_iterations = iterations < kCalibrationIterations ? iterations : kCalibrationIterations;
    calibrating_ = true;
    for (int k = 0; k < kCalibrationSteps; ++k) step(measured, reference);
    calibrating_ = false;
    settings_.max_iterations = iterations;
    interference_.clear();
    reset();
  }

  // One control step at the measured state `measured` (the state at the start of this
  // interval) with the reference window `reference` (n rows; column j is x_ref at j intervals
  // ahead, for j = 0..horizon; fewer columns hold the last one, so one column is a constant
  // reference). Returns the result, valid until the next call.
  template <typename Derived>
  const StepResult& step(const State& measured, const Eigen::MatrixBase<Derived>& reference) noexcept {
    static_assert(Derived::RowsAtCompileTime == kStateSize || Derived::RowsAtCompileTime == Eigen::Dynamic,
                  "the reference window needs one row per state coordinate");
    const bool timed = !settings_.deterministic && settings_.clock.valid();
    const std::int64_t start_ns = timed ? settings_.clock.now() : 0;
    StepResult& out = result_;
    out.iterations = 0;
    out.faults = 0;
    out.cost = std::numeric_limits<Scalar>::quiet_NaN();
    out.termination = Termination::kSkipped;
    out.horizon = problem_.horizon();

    if (error_ || measured.size() != state_size() || reference.rows() != state_size() || reference.cols() < 1) {
      out.faults |= status_bit(StepStatus::kInvalidSettings);
      out.input = settings_.input_box.clamp(settings_.initial_input);
      return finish(out, start_ns, timed);
    }
    if (!measured.allFinite()) {
      // Sensor fault: hold the last input, leave the controller state for the next good sample.
      out.faults |= status_bit(StepStatus::kNonFiniteMeasurement);
      out.input = input_previous_;
      out.gains = last_good_gains_;
      hold_prediction(out);
      ++gap_;
      return finish(out, start_ns, timed);
    }
    if (!load_reference(measured, reference)) out.faults |= status_bit(StepStatus::kNonFiniteReference);
    const bool predicted = predict();
    const StateFlags flagged = monitor_flags(measured, predicted);
    if (flagged.any()) out.faults |= status_bit(StepStatus::kInconsistentMeasurement);
    const State state = estimate(measured, predicted, flagged);
    out.disturbance = disturbance_;
    out.model_bias = problem_.model_bias();
    out.model_distrusted = distrust_.distrusted();
    prepare_initial_conditions(state);

    if (manual_) {
      out.termination = Termination::kManual;
      track_input(manual_input_);
      hold_prediction(out);
      apply(out, manual_input_);
      return finish(out, start_ns, timed);
    }

    // With fallback gains the fallback holds until the state is back inside the training box
    // itself (a hysteresis of domain_margin), so that a state on the widened box's edge does
    // not switch between the model's gains and the fallback's every step.
    const Scalar margin = on_fallback_gains_ ? Scalar(0) : settings_.domain_margin;
    if (!in_domain(measured, margin) || !in_domain(state, margin)) {
      out.faults |= status_bit(StepStatus::kMeasurementOutOfDomain);
      if (!frozen_) switch_to_fallback_gains();
      apply_fallback(out);
      return finish(out, start_ns, timed);
    }
    on_fallback_gains_ = false;

    if (frozen_) {
      out.termination = Termination::kFrozen;
      apply_fallback(out);  // the PID law with the held gains, as the fallbacks use it
      return finish(out, start_ns, timed);
    }
    optimise(out, start_ns, timed);
    return finish(out, start_ns, timed);
  }

  // Stops (or resumes) the adaptation: while frozen, step() applies the PID law with the gains
  // of the last good step (status kGainsFrozen); the controller state advances as usual. The
  // paper's frozen-gain disturbance test, and the fixed-gain PID (frozen from the start with
  // initial_gains), use this.
  void freeze_gains(bool frozen) noexcept { frozen_ = frozen; }
  // Changes the time budget from the next step on (for example when the loop's spare time
  // shrinks); 0 restores 10 % of dt.
  void set_budget_us(double budget_us) noexcept { settings_.budget_us = budget_us > 0.0 ? budget_us : 0.0; }
  // Changes the iteration cap from the next step on (in deterministic mode, the budget).
  void set_max_iterations(int iterations) noexcept { settings_.max_iterations = iterations > 0 ? iterations : 0; }
  bool gains_frozen() const noexcept { return frozen_; }

  // Externally supplied gains (gain scheduling), F order as StepResult::gains: clipped to the
  // gain box and, with adapt = false, applied as they are from the next step on (the optimiser
  // bypassed: freeze_gains(true)); with adapt = true, the warm start of the next optimisation
  // (every vector of a per-step schedule). Returns false, changing nothing, for a wrong size,
  // a non-finite entry or gains that violate the constraint.
  bool set_gains(const GainVector& gains, bool adapt) noexcept {
    const int p = gain_count();
    if (error_ || gains.size() != p || !gains.allFinite()) return false;
    GainVector clipped(p);  // filled entry by entry: GCC 12 sees a possibly negative size in a copy
    for (int a = 0; a < p; ++a) {
      clipped(a) = detail::safe_clip(gains(a), settings_.gain_lower(a), settings_.gain_upper(a), gains(a));
    }
    if (!problem_.feasible(clipped.data())) return false;
    last_good_gains_ = clipped;
    for (int k = 0; k < problem_.gain_vectors(); ++k) parameters_.segment(k * p, p) = clipped;
    frozen_ = !adapt;
    return true;
  }

  // Feed-forward input u_ff, added to the PID output in the rollout (held over the horizon) and
  // in the applied law until changed (reset() keeps it). Returns false, changing nothing, for a
  // non-finite entry.
  bool set_feedforward(const InputVector& feedforward) noexcept {
    if (feedforward.size() != input_size() || !feedforward.allFinite()) return false;
    problem_.feedforward() = feedforward;
    return true;
  }

  // Manual mode: from the next step on, step() applies `input` (clamped to the input box; a
  // non-finite entry holds the last input; one of the wrong size is ignored) with status kManual, and the controller state keeps
  // tracking the measurement. For kPerCoordinate gains the error integral of each coordinate
  // with Ki != 0 is back-calculated every manual step so that the PID law with the held gains
  // gives the manual input: switching back (set_automatic()) starts from it without a bump.
  void set_manual(const InputVector& input) noexcept {
    manual_ = true;
    if (input.size() != input_size()) return;
    for (int i = 0; i < input_size(); ++i) {
      manual_input_(i) = std::isfinite(static_cast<double>(input(i))) ? input(i) : input_previous_(i);
    }
    manual_input_ = settings_.input_box.clamp(manual_input_);
  }
  void set_automatic() noexcept { manual_ = false; }
  bool manual() const noexcept { return manual_; }

  // The horizon cost at `parameters` (parameter_count() entries) for the measured state and
  // reference as step() would see them now, without changing the controller; also its
  // gradient when `gradient` is not null. The barrier uses rho. For tests and analysis. The
  // state estimator is not applied: `measured` is taken as the state (the model bias it has
  // learnt so far stays in the rollout).
  template <typename Derived>
  Scalar cost(const State& measured, const Eigen::MatrixBase<Derived>& reference, const Scalar* parameters,
              Scalar* gradient = nullptr, double rho = 1.0) noexcept {
    if (error_ || measured.size() != state_size() || reference.rows() != state_size() || reference.cols() < 1) {
      return std::numeric_limits<Scalar>::quiet_NaN();
    }
    load_reference(measured, reference);
    prepare_initial_conditions(measured);
    return problem_.evaluate(parameters, Scalar(1.0 / rho), gradient);
  }

  // The optimisation variables after the last step (warm start of the next one).
  const ParameterVector& parameters() const noexcept { return parameters_; }
  // The integral state of the PID law: the error integral e_int, or with
  // IntegralForm::kGainWeighted the integral term I of each input (input units).
  const State& integral_error() const noexcept { return integral_; }
  // The rollout of the last evaluation (step() or cost()): states 0..horizon, inputs
  // 0..horizon-1 (optimiser saturation).
  const State& predicted_state(int j) const noexcept { return problem_.predicted_state(j); }
  const InputVector& predicted_input(int j) const noexcept { return problem_.predicted_input(j); }
  // e_int_j of the last rollout (inside the integral's box).
  const State& predicted_integral(int j) const noexcept { return problem_.predicted_integral(j); }

 private:
  using Lbfgs = detail::ProjectedLbfgs<Scalar, kMaxParameters, kMaxLbfgsHistory>;

  // The settings' problems, for a model of n states and m inputs.
  static const char* check(const Settings& s, int n, int m) noexcept {
    if (!sized(s, n, m)) {
      return "the settings' vectors must have the model's sizes (n entries for a state vector, m for an input vector)";
    }
    const int p = Problem::gain_count(s);
    if (s.horizon < 1 || s.horizon > MaxHorizon) return "horizon must be in 1..MaxHorizon";
    if (!(s.dt > Scalar(0)) || !std::isfinite(static_cast<double>(s.dt))) return "dt must be positive and finite";
    if (s.gain_structure == GainStructure::kPerCoordinate && m > n) {
      return "kPerCoordinate needs at most as many inputs as states";
    }
    if (s.gain_structure == GainStructure::kPerCoordinate && s.derivative_signal == DerivativeSignal::kVelocityError &&
        n != 2 * m) {
      return "kVelocityError needs a state [positions; velocities] with n == 2 m";
    }
    if (s.gain_lower.size() != p || s.gain_upper.size() != p) {
      return "gain_lower and gain_upper need one entry per gain (3 m for kPerCoordinate, 3 n m for kFullMatrix)";
    }
    if (!s.gain_lower.allFinite() || !s.gain_upper.allFinite() || !(s.gain_lower.array() <= s.gain_upper.array()).all()) {
      return "the gain box must be finite with gain_lower <= gain_upper";
    }
    // False for NaN too.
    const auto in_gain_box = [&s](const auto& gains) {
      return (gains.array() >= s.gain_lower.array()).all() && (gains.array() <= s.gain_upper.array()).all();
    };
    if (s.initial_gains.size() != 0 && s.initial_gains.size() != p) return "initial_gains must be empty or have one entry per gain";
    if (s.initial_gains.size() == p && !in_gain_box(s.initial_gains)) return "initial_gains must lie in the gain box";
    if (s.fallback_gains.size() != 0 && s.fallback_gains.size() != p) {
      return "fallback_gains must be empty or have one entry per gain";
    }
    if (s.fallback_gains.size() == p && !in_gain_box(s.fallback_gains)) {
      return "fallback_gains must be finite and lie in the gain box";
    }
    if (!s.input_box.lower.allFinite() || !s.input_box.upper.allFinite() ||
        !(s.input_box.lower.array() < s.input_box.upper.array()).all()) {
      return "the input box must be finite with lower < upper";
    }
    if (!s.initial_input.allFinite()) return "initial_input must be finite";
    if (!(s.state_weight.array() >= Scalar(0)).all() || !(s.terminal_weight.array() >= Scalar(0)).all() ||
        !(s.input_weight.array() >= Scalar(0)).all() || !s.state_weight.allFinite() || !s.terminal_weight.allFinite() ||
        !s.input_weight.allFinite()) {
      return "the weights Q, Q_T and R must be finite and non-negative";
    }
    if (!(s.regularization_weight >= Scalar(0))) return "regularization_weight must be non-negative";
    if (s.gain_regularization_scale.size() != 0 &&
        (s.gain_regularization_scale.size() != p || !s.gain_regularization_scale.allFinite() ||
         !(s.gain_regularization_scale.array() > Scalar(0)).all())) {
      return "gain_regularization_scale must be empty or have one finite, positive entry per gain";
    }
    if (!s.setpoint_weight.allFinite() || !s.derivative_setpoint_weight.allFinite()) {
      return "setpoint_weight and derivative_setpoint_weight must be finite";
    }
    if (!(s.derivative_filter_time >= Scalar(0)) || !std::isfinite(static_cast<double>(s.derivative_filter_time))) {
      return "derivative_filter_time must be finite and non-negative";
    }
    if (!(s.input_rate_weight.array() >= Scalar(0)).all() || !s.input_rate_weight.allFinite()) {
      return "input_rate_weight must be finite and non-negative";
    }
    if (!(s.gain_smoothness_weight >= Scalar(0)) || !std::isfinite(static_cast<double>(s.gain_smoothness_weight))) {
      return "gain_smoothness_weight must be finite and non-negative";
    }
    if (s.gain_regularization != GainRegularization::kTowardsZero &&
        s.gain_regularization != GainRegularization::kTowardsInitialGains &&
        s.gain_regularization != GainRegularization::kTowardsLastGains &&
        s.gain_regularization != GainRegularization::kTowardsInitialProportionalDerivative) {
      return "gain_regularization must be one of the GainRegularization values";
    }
    if (s.saturation == InputSaturation::kSmooth && !(s.saturation_width > Scalar(0))) {
      return "saturation_width must be positive for kSmooth";
    }
    if (!(s.adam.learning_rate > 0.0) || !(s.adam.beta1 >= 0.0 && s.adam.beta1 < 1.0) ||
        !(s.adam.beta2 >= 0.0 && s.adam.beta2 < 1.0) || !(s.adam.epsilon > 0.0)) {
      return "Adam needs learning_rate > 0, beta1 and beta2 in [0, 1), epsilon > 0";
    }
    if (s.optimiser != Optimiser::kAdam && s.optimiser != Optimiser::kLbfgs) {
      return "optimiser must be one of the Optimiser values";
    }
    if (s.lbfgs.history < 1 || s.lbfgs.history > kMaxLbfgsHistory ||
        !(s.lbfgs.sufficient_decrease > 0.0 && s.lbfgs.sufficient_decrease < 0.5) || !(s.lbfgs.first_step > 0.0) ||
        s.lbfgs.max_backtracks < 1) {
      return "L-BFGS needs history in [1, 5], sufficient_decrease in (0, 0.5), first_step > 0, max_backtracks >= 1";
    }
    if (s.max_iterations < 0) return "max_iterations must be non-negative";
    if (!(s.gain_tolerance >= Scalar(0))) return "gain_tolerance must be non-negative";
    if (!(s.budget_us >= 0.0) || !(s.budget_margin >= 0.0)) return "budget_us and budget_margin must be non-negative";
    if (!s.deterministic && !s.clock.valid()) return "a timed controller needs a clock (or deterministic = true)";
    if (!(s.domain_margin >= Scalar(0))) return "domain_margin must be non-negative";
    if (!(s.innovation_limit >= Scalar(0))) return "innovation_limit must be non-negative";
    if (!(s.integral_lower.array() <= Scalar(0)).all() || !(s.integral_upper.array() >= Scalar(0)).all()) {
      return "integral_lower must be <= 0 and integral_upper >= 0 (the box holds the integral 0 of reset()), not NaN";
    }
    if (s.anti_windup_strategy != AntiWindupStrategy::kConditionalIntegration &&
        s.anti_windup_strategy != AntiWindupStrategy::kBackCalculation) {
      return "anti_windup_strategy must be one of the AntiWindupStrategy values";
    }
    if (!(s.tracking_time_constant > Scalar(0))) return "tracking_time_constant must be positive";
    if (s.anti_windup && s.anti_windup_strategy == AntiWindupStrategy::kBackCalculation &&
        s.gain_structure != GainStructure::kPerCoordinate) {
      return "anti_windup_strategy kBackCalculation needs kPerCoordinate gains (with kFullMatrix the input "
             "correction has no unique error-integral preimage)";
    }
    if (s.integral_form != IntegralForm::kErrorIntegral && s.integral_form != IntegralForm::kGainWeighted) {
      return "integral_form must be one of the IntegralForm values";
    }
    if (s.integral_form == IntegralForm::kGainWeighted) {
      if (s.gain_structure != GainStructure::kPerCoordinate) {
        return "integral_form kGainWeighted needs kPerCoordinate gains (each integral term feeds one input)";
      }
      if (s.integral_lower.array().isFinite().any() || s.integral_upper.array().isFinite().any()) {
        return "integral_form kGainWeighted takes no integral box (integral_lower, integral_upper bound the error "
               "integral of kErrorIntegral)";
      }
    }
    const auto finite_non_negative = [](const auto& v) { return (v.array() >= Scalar(0)).all() && v.allFinite(); };
    if (!finite_non_negative(s.error_deadband)) return "error_deadband must be finite and non-negative";
    if (!finite_non_negative(s.error_penalty_width)) return "error_penalty_width must be finite and non-negative";
    if (!(s.input_rate_limit.array() > Scalar(0)).all()) return "input_rate_limit must be positive (+inf: off)";
    if (!((s.estimator.state_gain.array() >= Scalar(0)).all() && (s.estimator.state_gain.array() <= Scalar(1)).all() &&
          (s.estimator.disturbance_gain.array() >= Scalar(0)).all() &&
          (s.estimator.disturbance_gain.array() <= Scalar(1)).all() &&
          (s.estimator.model_bias_gain.array() >= Scalar(0)).all() &&
          (s.estimator.model_bias_gain.array() <= Scalar(1)).all() &&
          (s.estimator.model_bias_fast_gain.array() >= Scalar(0)).all() &&
          (s.estimator.model_bias_fast_gain.array() <= Scalar(1)).all())) {
      return "the estimator's state_gain, disturbance_gain, model_bias_gain and model_bias_fast_gain must lie in "
             "[0, 1]";
    }
    if (!(s.estimator.model_bias_jump > Scalar(0) && std::isfinite(static_cast<double>(s.estimator.model_bias_jump)))) {
      return "the estimator's model_bias_jump must be positive and finite";
    }
    if (!(s.estimator.model_distrust_share >= Scalar(0) && s.estimator.model_distrust_share < Scalar(1)) ||
        s.estimator.model_distrust_steps < 1) {
      return "the estimator's model_distrust_share must lie in [0, 1) and model_distrust_steps be >= 1";
    }
    if (Constraint::kActive) {
      if (!(s.barrier.rho_start > 0.0 && s.barrier.rho_end > 0.0) || s.barrier.iterations < 0) {
        return "the barrier needs rho_start, rho_end > 0 and iterations >= 0";
      }
    }
    return nullptr;
  }

  // Whether every vector of `s` has the size of its kind (a runtime-sized settings object can be
  // given vectors of other sizes).
  static bool sized(const Settings& s, int n, int m) noexcept {
    for (const auto* x : {&s.state_weight, &s.terminal_weight, &s.reference_init, &s.setpoint_weight,
                          &s.derivative_setpoint_weight, &s.error_deadband, &s.error_penalty_width, &s.integral_lower, &s.integral_upper,
                          &s.state_domain.lower, &s.state_domain.upper,
                          &s.estimator.state_gain, &s.estimator.disturbance_gain, &s.estimator.model_bias_gain,
                          &s.estimator.model_bias_fast_gain}) {
      if (x->size() != n) return false;
    }
    for (const auto* u : {&s.input_weight, &s.input_rate_weight, &s.input_rate_limit, &s.input_box.lower,
                          &s.input_box.upper, &s.initial_input}) {
      if (u->size() != m) return false;
    }
    return s.angle_wraparound.size() == n;
  }

  // Copies the reference window into the problem, replacing non-finite entries (StepStatus::
  // kNonFiniteReference). Returns false if it replaced any.
  template <typename Derived>
  bool load_reference(const State& measured, const Eigen::MatrixBase<Derived>& reference) noexcept {
    auto& columns = problem_.reference();
    const int available = static_cast<int>(reference.cols());
    bool clean = true;
    for (int j = 0; j <= problem_.horizon(); ++j) {
      const int source = j < available ? j : available - 1;
      for (int i = 0; i < state_size(); ++i) {
        Scalar value = static_cast<Scalar>(reference(i, source));
        if (!std::isfinite(static_cast<double>(value))) {
          clean = false;
          value = j > 0 ? columns(i, j - 1) : (has_reference_ ? last_reference_(i) : measured(i));
        }
        columns(i, j) = value;
      }
    }
    return clean;
  }

  // e_int_0 and e_deri_0 from the stored controller state and the new measurement (nothing is
  // stored here; commit() does that once the step is decided).
  void prepare_initial_conditions(const State& measured) noexcept {
    const auto& columns = problem_.reference();
    problem_.initial_state() = measured;
    problem_.previous_input() = input_previous_;
    if (settings_.gain_regularization == GainRegularization::kTowardsLastGains) {
      for (int a = 0; a < gain_count(); ++a) problem_.gain_centre()[a] = last_good_gains_(a);
    }
    const Scalar dt = settings_.dt;
    if (!has_previous_) {
      // e_deri_0 = (x_ref_0 - x_ref_init) / dT - d/dt phi(0, x_0, u_init), with u_init the
      // input held before the first step (the true first input is not known yet).
      typename Model::Input z(1 + state_size() + input_size());
      typename Model::Output y(state_size());
      z(0) = Scalar(0);
      z.template segment<kStateSize>(1, state_size()) = measured;
      z.template segment<kInputSize>(1 + state_size(), input_size()) = input_previous_;
      model_->forward_and_jacobian(z, y, jacobian_, workspace_);
      problem_.initial_integral().setZero(state_size());
      const State step = columns.col(0) - settings_.reference_init;
      problem_.initial_derivative() =
          (step - problem_.derivative_setpoint_offset().cwiseProduct(step)) / dt - jacobian_.col(0);
      return;
    }
    // Trapezoid on the measured errors over the (gap_ intervals long) last interval, with the
    // reference of its start held; every error through the deadband (identity without one).
    const Scalar span = dt * Scalar(gap_);
    const State error_now = problem_.deadbanded(problem_.wrapped(columns.col(0) - measured));
    const State error_before = problem_.deadbanded(problem_.wrapped(r_previous_ - x_previous_));
    const State increment =
        Scalar(0.5) * span * (error_before + problem_.deadbanded(problem_.wrapped(r_previous_ - measured)));
    const bool back_calculation =
        settings_.anti_windup && settings_.anti_windup_strategy == AntiWindupStrategy::kBackCalculation;
    const bool conditional = settings_.anti_windup && !back_calculation;
    State integral = integral_;
    for (int l = 0; l < state_size(); ++l) {
      // kGainWeighted: I_l integrates Ki_l times the increment, with the gains of the last step.
      const Scalar weight = problem_.gain_weighted() && l < input_size() ? last_good_gains_(input_size() + l) : Scalar(1);
      if (!(conditional && winds_up(l, increment(l)))) integral(l) += weight * increment(l);
      if (back_calculation && l < input_size()) {
        // Ki_l e_int_l += span / T_t (u_l - v_l) with the last step's input u (as applied,
        // held over the span), its PID output v and its gains (kPerCoordinate: e_int_l feeds
        // input l alone); skipped where Ki_l == 0. kGainWeighted: I_l += span / T_t (u_l - v_l).
        const Scalar ki = input_per_integral(l);
        if (ki != Scalar(0)) {
          integral(l) += span / settings_.tracking_time_constant * (input_previous_(l) - output_previous_(l)) / ki;
        }
      }
      integral(l) = detail::safe_clip(integral(l), settings_.integral_lower(l), settings_.integral_upper(l), Scalar(0));
    }
    problem_.initial_integral() = integral;
    problem_.initial_derivative() =
        (problem_.wrapped(error_now - error_before) -
         problem_.derivative_setpoint_offset().cwiseProduct(columns.col(0) - r_previous_)) /
        span;
    if (problem_.derivative_filtered()) {
      // The filter over the last span (a = T_f / (T_f + span)), from the last committed value.
      const Scalar a = settings_.derivative_filter_time / (settings_.derivative_filter_time + span);
      problem_.initial_derivative() = a * derivative_ + (Scalar(1) - a) * problem_.initial_derivative();
    }
  }

  // Whether adding `increment` to e_int of coordinate l would push an input that saturated in
  // the last step further out, with the gains of the last step.
  bool winds_up(int l, Scalar increment) const noexcept {
    const int p = gain_count();
    for (int a = 0; a < p; ++a) {
      if (problem_.col(a) != state_size() + l) continue;
      const int i = problem_.row(a);
      const Scalar push = last_good_gains_(a) * increment;
      if (output_previous_(i) > settings_.input_box.upper(i) && push > Scalar(0)) return true;
      if (output_previous_(i) < settings_.input_box.lower(i) && push < Scalar(0)) return true;
    }
    return false;
  }

  // The model's prediction of this measurement, phi(dT, x, u) from the previous step's state
  // (the measurement, or the estimate) with the input applied since, into prediction_: only
  // right after a normal step (not across a gap), and only when the measurement check or the
  // estimator needs it. Returns whether it predicted.
  bool predict() noexcept {
    if (!has_previous_ || gap_ != 1) return false;
    if (!(settings_.innovation_limit > Scalar(0)) && !settings_.estimator.enabled) return false;
    typename Model::Input z(1 + state_size() + input_size());
    z(0) = settings_.dt;
    z.template segment<kStateSize>(1, state_size()) = x_previous_;
    z.template segment<kInputSize>(1 + state_size(), input_size()) = input_previous_;
    model_->forward(z, prediction_, workspace_);
    prediction_ += problem_.model_bias();
    return true;
  }

  // The coordinates of `measured` that the measurement monitor flags: those it checks whose
  // innovation against prediction_ (plus the estimated output disturbance) exceeds the limit.
  // None without a prediction.
  StateFlags monitor_flags(const State& measured, bool predicted) const noexcept {
    StateFlags flags = StateFlags::Constant(state_size(), false);
    if (!predicted) return flags;
    for (int i = 0; i < state_size(); ++i) {
      flags(i) = monitored(i) && !(std::fabs(measured(i) - prediction_(i) - disturbance_(i)) <= innovation_bound(i));
    }
    return flags;
  }

  // Whether the measurement monitor checks coordinate i (a positive limit and a finite box).
  bool monitored(int i) const noexcept {
    return settings_.innovation_limit > Scalar(0) && std::isfinite(static_cast<double>(innovation_bound(i)));
  }

  // The measurement monitor's limit on coordinate i's innovation, innovation_limit x the state
  // box's width (not finite where the box is not: no check there); also the bias clip's.
  Scalar innovation_bound(int i) const noexcept {
    return settings_.innovation_limit * (settings_.state_domain.upper(i) - settings_.state_domain.lower(i));
  }

  // The state the step acts on; updates the output disturbance d and shifts the loaded
  // reference by -d (StateEstimatorSettings). Without the estimator: the measurement, and no
  // shift. Every step that gets here ends in apply(), so d is updated in place (and the
  // estimate, the problem's initial state, is stored there as x_previous_). `flagged`: the
  // measurement monitor's flags of this step (monitor_flags), the change detector's gate.
  State estimate(const State& measured, bool predicted, const StateFlags& flagged) noexcept {
    const auto& e = settings_.estimator;
    if (!e.enabled) return measured;
    State state;
    if (predicted) {
      const State innovation = measured - prediction_ - disturbance_;
      if (e.model_distrust_share > Scalar(0)) {
        distrust_.update(flagged.any(), e.model_distrust_share, e.model_distrust_steps);
      }
      if (distrust_.distrusted()) {
        // State gain 1, the same expression: with state_gain 1 already, bit for bit the same.
        state = prediction_ + innovation;
      } else {
        state = prediction_ + e.state_gain.cwiseProduct(innovation);
      }
      // The one-interval model error the bias learns: w + innovation (the innovation is taken
      // against a prediction that includes w), or from the last measurement.
      State sample = problem_.model_bias() + innovation;
      if (e.model_bias_from_measurements) {
        // The model from the last measurement, not from the estimate (StateEstimatorSettings).
        typename Model::Input z(1 + state_size() + input_size());
        z(0) = settings_.dt;
        z.template segment<kStateSize>(1, state_size()) = measured_previous_ - disturbance_;
        z.template segment<kInputSize>(1 + state_size(), input_size()) = input_previous_;
        model_->forward(z, measured_prediction_, workspace_);
        sample = measured - disturbance_ - measured_prediction_;
      }
      // The clip and the change detector's gate (model_bias_jump_needs_flag) act where the
      // monitor checks the coordinate; the gate is open where it flags it.
      StateFlags may_jump = StateFlags::Constant(state_size(), true);
      for (int i = 0; i < state_size(); ++i) {
        if (!monitored(i)) continue;
        if (e.model_bias_clipped) {
          const Scalar limit = innovation_bound(i);
          const Scalar w = problem_.model_bias()(i);
          sample(i) = w + std::min(std::max(sample(i) - w, -limit), limit);
        }
        if (e.model_bias_jump_needs_flag) may_jump(i) = flagged(i);
      }
      StateFlags jumped(state_size());
      bias_tracker_.update(problem_.model_bias(), sample, e.model_bias_gain, e.model_bias_fast_gain,
                           e.model_bias_jump, may_jump, e.model_bias_running_mean, jumped);
      // A jump says the model was wrong over the steps the detector took to see it, and the
      // estimate followed the model's prediction all that while: it restarts at the measurement.
      if (e.estimate_restart) {
        for (int i = 0; i < state_size(); ++i) {
          if (jumped(i)) state(i) = measured(i) - disturbance_(i);
        }
      }
      disturbance_ += e.disturbance_gain.cwiseProduct(innovation);
    } else {
      state = measured - disturbance_;
    }
    if (!state.allFinite() || !disturbance_.allFinite() || !problem_.model_bias().allFinite()) {
      // A model that overflowed: restart the observer at the measurement.
      state = measured;
      disturbance_.setZero(state_size());
      problem_.model_bias().setZero(state_size());
      bias_tracker_.reset(state_size());
    }
    auto& columns = problem_.reference();
    for (int j = 0; j <= problem_.horizon(); ++j) columns.col(j) -= disturbance_;
    measured_previous_ = measured;
    return state;
  }

  // Inside the training box widened on each side by `widening` times its width.
  bool in_domain(const State& x, Scalar widening) const noexcept {
    const State margin = widening * (settings_.state_domain.upper - settings_.state_domain.lower);
    for (int i = 0; i < state_size(); ++i) {
      // An infinite box (no domain) has an infinite or NaN margin: treat as unbounded.
      const Scalar lo = settings_.state_domain.lower(i), hi = settings_.state_domain.upper(i);
      if (!std::isfinite(static_cast<double>(lo)) || !std::isfinite(static_cast<double>(hi))) continue;
      if (x(i) < lo - margin(i) || x(i) > hi + margin(i)) return false;
    }
    return true;
  }

  Scalar inverse_rho(int iteration) const noexcept {
    if (!Constraint::kActive) return Scalar(0);
    if (settings_.optimiser == Optimiser::kLbfgs) return Scalar(1.0 / settings_.barrier.rho_end);
    const int length = settings_.barrier.iterations > 0 ? settings_.barrier.iterations : settings_.max_iterations;
    const double fraction = length > 1 ? static_cast<double>(iteration < length ? iteration : length - 1) / (length - 1) : 1.0;
    const double rho = settings_.barrier.rho_start + (settings_.barrier.rho_end - settings_.barrier.rho_start) * fraction;
    return Scalar(1.0 / rho);
  }

  // Warm start: shift a per-step sequence by one step; make every gain vector feasible.
  void warm_start() noexcept {
    const int p = gain_count();
    const int vectors = problem_.gain_vectors();
    if (settings_.gain_schedule == GainSchedule::kPerStep && vectors > 1) {
      for (int k = 0; k + 1 < vectors; ++k) parameters_.segment(k * p, p) = parameters_.segment((k + 1) * p, p);
    }
    for (int k = 0; k < vectors; ++k) make_feasible(parameters_.data() + k * p);
    if (settings_.optimiser == Optimiser::kLbfgs) {
      if (settings_.gain_schedule == GainSchedule::kPerStep && vectors > 1) lbfgs_.shift_blocks(p);
      lbfgs_.begin(parameters_);
    }
    if (settings_.adam.reset_moments_each_step) {
      moment1_.setZero();
      moment2_.setZero();
      adam_step_ = 0;
    }
  }

  // Gain a of the first step: initial_gains, or the centre of the gain box.
  Scalar initial_gain(int a) const noexcept {
    return settings_.initial_gains.size() == gain_count()
               ? settings_.initial_gains(a)
               : Scalar(0.5) * (settings_.gain_lower(a) + settings_.gain_upper(a));
  }

  bool initial_gains_feasible() const noexcept {
    const int p = gain_count();
    std::array<Scalar, static_cast<std::size_t>(kMaxGains)> gains{};
    for (int a = 0; a < p; ++a) gains[static_cast<std::size_t>(a)] = initial_gain(a);
    return problem_.feasible(gains.data());
  }

  // Moves infeasible gains towards the initial gains (feasible, checked at construction)
  // until g > 0.
  void make_feasible(Scalar* gains) const noexcept {
    if (!Constraint::kActive || problem_.feasible(gains)) return;
    const int p = gain_count();
    std::array<Scalar, static_cast<std::size_t>(kMaxGains)> anchor{};
    for (int a = 0; a < p; ++a) anchor[static_cast<std::size_t>(a)] = initial_gain(a);
    Scalar weight = Scalar(0.5);
    std::array<Scalar, static_cast<std::size_t>(kMaxGains)> trial{};
    for (int attempt = 0; attempt < 40; ++attempt, weight *= Scalar(0.5)) {
      for (int a = 0; a < p; ++a) {
        trial[static_cast<std::size_t>(a)] = weight * gains[a] + (Scalar(1) - weight) * anchor[static_cast<std::size_t>(a)];
      }
      if (problem_.feasible(trial.data())) break;
    }
    for (int a = 0; a < p; ++a) gains[a] = problem_.feasible(trial.data()) ? trial[static_cast<std::size_t>(a)] : anchor[static_cast<std::size_t>(a)];
  }

  // One projected Adam step in place; returns the largest gain change.
  Scalar adam_update() noexcept {
    const int count = problem_.parameters();
    const int p = gain_count();
    // With the moments carried (reset_moments_each_step off) the count grows with every
    // iteration of every step: it stops short of overflow (beta^count is 0 long before).
    if (adam_step_ < std::numeric_limits<int>::max()) ++adam_step_;
    const double b1 = settings_.adam.beta1, b2 = settings_.adam.beta2;
    const Scalar correction1 = Scalar(1.0 - std::pow(b1, adam_step_));
    const Scalar correction2 = Scalar(1.0 - std::pow(b2, adam_step_));
    const Scalar lr = Scalar(settings_.adam.learning_rate), eps = Scalar(settings_.adam.epsilon);
    for (int a = 0; a < count; ++a) {
      const Scalar g = gradient_(a);
      moment1_(a) = Scalar(b1) * moment1_(a) + Scalar(1.0 - b1) * g;
      moment2_(a) = Scalar(b2) * moment2_(a) + Scalar(1.0 - b2) * g * g;
      const Scalar step = lr * (moment1_(a) / correction1) / (std::sqrt(moment2_(a) / correction2) + eps);
      const int gain = a % p;
      candidate_(a) = detail::safe_clip(parameters_(a) - step, settings_.gain_lower(gain), settings_.gain_upper(gain),
                                        parameters_(a));
    }
    if (Constraint::kActive) {
      // Backtrack each gain vector towards its (feasible) previous value until g > 0.
      for (int k = 0; k < problem_.gain_vectors(); ++k) {
        Scalar* trial = candidate_.data() + k * p;
        const Scalar* previous = parameters_.data() + k * p;
        int halvings = 0;
        while (!problem_.feasible(trial) && halvings < 30) {
          for (int a = 0; a < p; ++a) trial[a] = Scalar(0.5) * (trial[a] + previous[a]);
          ++halvings;
        }
        if (!problem_.feasible(trial)) {
          for (int a = 0; a < p; ++a) trial[a] = previous[a];
        }
      }
    }
    Scalar change = Scalar(0);
    for (int a = 0; a < count; ++a) {
      const Scalar d = std::fabs(candidate_(a) - parameters_(a));
      change = d > change ? d : change;
      parameters_(a) = candidate_(a);
    }
    return change;
  }

  // An L-BFGS trial outside g(F) > 0 moves half way back towards the accepted point until every
  // gain vector satisfies it, without spending evaluations (the accepted point does: warm_start()
  // made it feasible). One still outside after 40 halvings costs +inf, which the line search
  // rejects like any non-finite trial.
  void shorten_to_feasible() noexcept {
    if (!Constraint::kActive) return;
    const int p = gain_count();
    for (int halvings = 0; halvings < 40; ++halvings) {
      bool feasible = true;
      for (int k = 0; k < problem_.gain_vectors() && feasible; ++k) feasible = problem_.feasible(lbfgs_.trial().data() + k * p);
      if (feasible) return;
      lbfgs_.shorten();
    }
  }

  void optimise(StepResult& out, std::int64_t start_ns, bool timed) noexcept {
    warm_start();
    const int count = problem_.parameters();
    gradient_.resize(count);
    candidate_.resize(count);
    start_parameters_ = parameters_;
    const std::int64_t budget_ns = static_cast<std::int64_t>(settings_.effective_budget_us() * 1e3);
    const double grow = 1.0 + settings_.budget_margin;
    out.termination = Termination::kIterationLimit;
    const bool lbfgs = settings_.optimiser == Optimiser::kLbfgs;
    bool finite = true;
    int iteration = 0;
    for (; iteration < settings_.max_iterations; ++iteration) {
      std::int64_t before = 0;
      if (timed) {
        before = settings_.clock.now();
        // The final evaluation (forward only) costs less than an iteration; until it has been
        // measured once, an iteration's estimate stands in for it.
        const std::int64_t iteration_estimate = iteration_ns_.median();
        const std::int64_t final_estimate = final_measured_ ? final_ns_.median() : iteration_estimate;
        const std::int64_t typical = iteration_estimate + final_estimate;
        // At most a quarter of the budget: where interrupts cost more than that, no reserve
        // keeps the deadline, and the optimiser keeps three quarters of its time.
        const std::int64_t reserve = interference_.reserve();
        const std::int64_t interference = reserve < budget_ns / 4 ? reserve : budget_ns / 4;
        const double need = grow * static_cast<double>(typical) + static_cast<double>(interference);
        if (!calibrating_ && static_cast<double>(before - start_ns) + need > static_cast<double>(budget_ns)) {
          out.termination = Termination::kBudgetExhausted;
          // Not even one iteration admitted: the estimates may be stale (measured in a slower
          // moment) and are refreshed only by running iterations. Shrink them by 1/8 per such
          // step, so that one iteration runs again within a few steps and measures the truth;
          // where it really does not fit, that probe overruns by at most one iteration.
          if (iteration == 0) shrink_estimates();
          break;
        }
      }
      if (lbfgs) {
        shorten_to_feasible();
        const Scalar c = problem_.evaluate(lbfgs_.trial().data(), inverse_rho(iteration), gradient_.data());
        const bool evaluated = std::isfinite(static_cast<double>(c)) && gradient_.allFinite();
        if (!evaluated && iteration == 0) {  // at the warm start itself: as Adam's
          finite = false;
          break;
        }
        const auto outcome = lbfgs_.tell(c, gradient_, evaluated, settings_.gain_tolerance);
        parameters_ = lbfgs_.point();
        if (timed) record(iteration_ns_, settings_.clock.now() - before);
        if (outcome == Lbfgs::Outcome::kConverged) {
          ++iteration;
          out.termination = Termination::kConverged;
          break;
        }
        continue;
      }
      const Scalar c = problem_.evaluate(parameters_.data(), inverse_rho(iteration), gradient_.data());
      if (!std::isfinite(static_cast<double>(c)) || !gradient_.allFinite()) {
        finite = false;
        break;
      }
      const Scalar change = adam_update();
      if (timed) record(iteration_ns_, settings_.clock.now() - before);
      if (change < settings_.gain_tolerance) {
        ++iteration;
        out.termination = Termination::kConverged;
        break;
      }
    }
    out.iterations = iteration;

    const std::int64_t before_final = timed ? settings_.clock.now() : 0;
    const int last = iteration > 0 ? iteration - 1 : 0;
    const Scalar c = finite ? problem_.evaluate(parameters_.data(), inverse_rho(last), nullptr)
                            : std::numeric_limits<Scalar>::quiet_NaN();
    InputVector output;
    problem_.pid_output(problem_.gains_of(parameters_.data(), 0), problem_.initial_error_vector(), output);
    if (timed) {
      record(final_ns_, settings_.clock.now() - before_final);
      final_measured_ = true;
    }
    bool prediction_finite = std::isfinite(static_cast<double>(c)) && output.allFinite();
    for (int j = 0; j <= problem_.horizon() && prediction_finite; ++j) prediction_finite = problem_.predicted_state(j).allFinite();
    if (!prediction_finite) {
      out.termination = finite ? out.termination : Termination::kSkipped;
      out.faults |= status_bit(StepStatus::kNonFiniteInputRejected);
      parameters_ = start_parameters_;
      apply_fallback(out);
      return;
    }
    out.cost = c;
    bool prediction_in_domain = true;
    for (int j = 0; j <= problem_.horizon(); ++j) {
      out.predicted_states.col(j) = problem_.predicted_state(j);
      if (j > 0 && !in_domain(problem_.predicted_state(j), settings_.domain_margin)) prediction_in_domain = false;
    }
    for (int j = 0; j < problem_.horizon(); ++j) out.predicted_inputs.col(j) = problem_.predicted_input(j);
    if (!prediction_in_domain) out.faults |= status_bit(StepStatus::kPredictionOutOfDomain);
    const int p = gain_count();
    last_good_gains_ = parameters_.head(p);
    apply(out, output);
  }

  // The input that one unit of coordinate i's integral state gives with the last good gains
  // (kPerCoordinate): Ki_i for the error integral, 1 for the gain-weighted integral term.
  Scalar input_per_integral(int i) const noexcept {
    return problem_.gain_weighted() ? Scalar(1) : last_good_gains_(input_size() + i);
  }

  // Bumpless transfer (manual mode, the fallback gains): the error integral of each coordinate
  // i with Ki_i != 0 such that the PID law with the last good gains gives `input`
  // (kPerCoordinate only; clipped to the integral's bounds). kGainWeighted: the integral term
  // itself, also where Ki_i = 0.
  void track_input(const InputVector& input) noexcept {
    if (settings_.gain_structure != GainStructure::kPerCoordinate) return;
    InputVector output;
    problem_.pid_output(last_good_gains_.data(), problem_.initial_error_vector(), output);
    for (int i = 0; i < input_size(); ++i) {
      const Scalar ki = input_per_integral(i);
      if (!(std::fabs(ki) > Scalar(0))) continue;
      Scalar& integral = problem_.initial_integral()(i);
      integral = detail::safe_clip(integral + (input(i) - output(i)) / ki, settings_.integral_lower(i),
                                   settings_.integral_upper(i), integral);
    }
  }

  // Out of the model's domain its gains are not trusted: with fallback_gains set, they become
  // the held gains and the warm start of the next optimisation, and the integral is
  // back-calculated (as set_manual's transfer) so that the switch does not bump the input.
  // Frozen gains (freeze_gains, set_gains without adapt) are the user's, not the model's: kept.
  void switch_to_fallback_gains() noexcept {
    const int p = gain_count();
    if (settings_.fallback_gains.size() != p) return;
    on_fallback_gains_ = true;
    if (last_good_gains_ == settings_.fallback_gains) return;
    last_good_gains_ = settings_.fallback_gains;
    for (int k = 0; k < problem_.gain_vectors(); ++k) parameters_.segment(k * p, p) = last_good_gains_;
    track_input(input_previous_);
  }

  // The PID law with the last good gains on the measured error, clamped (also the frozen-gain
  // step).
  void apply_fallback(StepResult& out) noexcept {
    InputVector output;
    problem_.pid_output(last_good_gains_.data(), problem_.initial_error_vector(), output);
    hold_prediction(out);
    apply(out, output);
  }

  // Clamps `output` (the PID output v) to the input box and the rate limit around the last
  // applied input, applies it, and commits the controller state.
  void apply(StepResult& out, const InputVector& output) noexcept {
    const auto& box = settings_.input_box;
    const InputVector fallback = input_previous_;
    for (int i = 0; i < input_size(); ++i) {
      // The box intersected with |u_k - u_{k-1}| <= r (u_{k-1} lies in the box, so the interval
      // is not empty; r = +inf leaves the box).
      const Scalar limit = settings_.input_rate_limit(i);
      const Scalar lo = std::max(box.lower(i), fallback(i) - limit);
      const Scalar hi = std::min(box.upper(i), fallback(i) + limit);
      out.input(i) = detail::safe_clip(output(i), lo, hi, fallback(i));
    }
    out.gains = last_good_gains_;
    x_previous_ = problem_.initial_state();
    r_previous_ = problem_.reference().col(0);
    last_reference_ = r_previous_ + disturbance_;  // as given, for load_reference()
    has_reference_ = true;
    integral_ = problem_.initial_integral();
    derivative_ = problem_.initial_derivative();
    input_previous_ = out.input;
    for (int i = 0; i < input_size(); ++i) output_previous_(i) = std::isfinite(static_cast<double>(output(i))) ? output(i) : out.input(i);
    has_previous_ = true;
    gap_ = 1;
  }

  void hold_prediction(StepResult& out) const noexcept {
    const State held = has_previous_ ? x_previous_ : State::Zero(state_size());
    for (int j = 0; j <= MaxHorizon; ++j) out.predicted_states.col(j) = held;
    out.predicted_inputs.setZero();
    for (int j = 0; j < MaxHorizon; ++j) out.predicted_inputs.col(j) = input_previous_;
  }

  void shrink_estimates() noexcept {
    iteration_ns_.shrink();
    final_ns_.shrink();
    interference_.shrink();
  }

  // Records a duration, and its excess over the median of its kind for the interrupt reserve.
  void record(detail::DurationHistory& history, std::int64_t value) noexcept {
    interference_.record(value, history.settled() ? history.median() : 0);
    history.add(value);
  }

  const StepResult& finish(StepResult& out, std::int64_t start_ns, bool timed) noexcept {
    if (out.termination != Termination::kSkipped) out.faults |= status_bit(status_of(out.termination));
    out.status = most_severe(out.faults);
    out.compute_us = timed ? 1e-3 * static_cast<double>(settings_.clock.now() - start_ns) : 0.0;
    return out;
  }

  const Model* model_;
  Settings settings_;
  const char* error_ = nullptr;
  Problem problem_;
  typename Model::Workspace workspace_;
  typename Model::Jacobian jacobian_;

  // Controller state.
  bool frozen_ = false;
  bool manual_ = false;
  bool on_fallback_gains_ = false;  // the out-of-domain fallback's gains apply (hysteresis)
  InputVector manual_input_;
  bool has_previous_ = false;
  bool has_reference_ = false;
  int gap_ = 1;
  State x_previous_;
  State r_previous_;
  State integral_;
  State derivative_;  // e_deri of the last committed step (the derivative filter's state)
  State last_reference_;
  // The model's prediction of this step's measurement, and the estimator's output
  // disturbance (StateEstimatorSettings).
  typename Model::Output prediction_;
  State disturbance_;
  // The last measurement and the model's prediction from it (model_bias_from_measurements).
  State measured_previous_;
  typename Model::Output measured_prediction_;
  detail::ModelBiasTracker<State> bias_tracker_;  // w's update (and its change detector)
  detail::ModelDistrust<Scalar> distrust_;        // the estimate is the measurement (model_distrust_share)
  InputVector input_previous_;
  InputVector output_previous_;
  GainVector last_good_gains_;

  // Optimiser state.
  ParameterVector parameters_;
  ParameterVector start_parameters_;
  ParameterVector gradient_;
  ParameterVector candidate_;
  ParameterVector moment1_;
  ParameterVector moment2_;
  int adam_step_ = 0;
  Lbfgs lbfgs_;
  detail::DurationHistory iteration_ns_;
  detail::DurationHistory final_ns_;
  detail::InterferenceReserve interference_;
  bool calibrating_ = false;
  static constexpr int kCalibrationSteps = 3;
  static constexpr int kCalibrationIterations = 9;
  bool final_measured_ = false;

  StepResult result_;
};

}  // namespace pinnpid
