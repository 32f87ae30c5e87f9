// CVODE-based ZOH simulator; the method is described in pinnpid/sim/zoh_simulator.hpp.
//
// How a call runs
// ---------------
//   mode = model.initial_mode(x0, u); CVodeReInit(0, x0); set the mode's root directions
//   for each requested time t_out:
//     while t < t_out:
//       CVode(t_out, CV_NORMAL) with the remaining step budget of the call
//       on CV_ROOT_RETURN: mode = model.mode_after_switch(...) (may project the state),
//                          CVodeReInit(t_root, state) -- the BDF history of the old mode is
//                          invalid across the switch, so every mode starts afresh at order 1
//     record the state
// Root finding only reports crossings in the requested direction, and CVODE ignores a switching
// function that is exactly zero at the restart point until it moves away from zero, so a
// switch does not immediately re-trigger itself.
//
// Callbacks never let a C++ exception cross the C library: they store it and return a failure
// code, and run() rethrows it after CVODE has returned.

#include "pinnpid/sim/zoh_simulator.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <exception>
#include <limits>
#include <sstream>
#include <utility>

#include "sundials_compat.hpp"

namespace pinnpid {

SimulationError::SimulationError(Kind kind, const std::string& message, std::string flag_name,
                                 int flag, double time, Eigen::VectorXd state)
    : std::runtime_error(message),
      kind_(kind),
      flag_name_(std::move(flag_name)),
      flag_(flag),
      time_(time),
      state_(std::move(state)) {}

namespace {

using sundials_compat::Real;

std::string format_vector(const Eigen::Ref<const Eigen::VectorXd>& v) {
  std::ostringstream out;
  out.precision(17);
  out << '[';
  for (Eigen::Index i = 0; i < v.size(); ++i) out << (i ? ", " : "") << v(i);
  out << ']';
  return out.str();
}

SimulationError bad_argument(const std::string& what) {
  return SimulationError(SimulationError::Kind::kBadArgument, "ZohSimulator: " + what);
}

void check_settings(const SimulatorSettings& s) {
  if (!std::isfinite(s.rtol) || !std::isfinite(s.atol) || s.rtol < 0.0 || s.atol < 0.0) {
    throw bad_argument("tolerances must be finite and >= 0 (rtol = " + std::to_string(s.rtol) +
                       ", atol = " + std::to_string(s.atol) + ")");
  }
  if (s.rtol == 0.0 && s.atol == 0.0) throw bad_argument("rtol and atol are both zero");
  if (s.max_steps_per_interval < 1) throw bad_argument("max_steps_per_interval must be >= 1");
  if (s.max_mode_switches_per_interval < 0) {
    throw bad_argument("max_mode_switches_per_interval must be >= 0");
  }
  if (s.max_order < 1 || s.max_order > 5) throw bad_argument("max_order must be in 1..5");
  if (!std::isfinite(s.max_step) || s.max_step < 0.0) {
    throw bad_argument("max_step must be finite and >= 0");
  }
}

}  // namespace

class ZohSimulator::Impl {
 public:
  Impl(std::shared_ptr<const OdeModel> model, SimulatorSettings settings)
      : model_(std::move(model)), settings_(settings) {
    if (!model_) throw bad_argument("model is null");
    check_settings(settings_);
    state_size_ = model_->state_size();
    input_size_ = model_->input_size();
    switching_count_ = model_->switching_function_count();
    if (state_size_ < 1 || input_size_ < 0 || switching_count_ < 0) {
      throw bad_argument("model '" + model_->name() + "' reports invalid sizes");
    }
    input_ = Eigen::VectorXd::Zero(input_size_);
    directions_ = Eigen::VectorXi::Zero(switching_count_);
    fired_ = Eigen::VectorXi::Zero(switching_count_);
    try {
      create_cvode();
    } catch (...) {
      release();
      throw;
    }
  }

  ~Impl() { release(); }
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;

  void run(const Eigen::VectorXd& x0, const Eigen::VectorXd& u, const double* times,
           std::size_t count, Eigen::MatrixXd& states);

  const OdeModel& model() const { return *model_; }
  const SimulatorSettings& settings() const { return settings_; }
  const SimulatorStats& stats() const { return stats_; }
  int state_size() const { return state_size_; }
  int input_size() const { return input_size_; }

 private:
  static int rhs_callback(Real t, N_Vector y, N_Vector ydot, void* self);
  static int jacobian_callback(Real t, N_Vector y, N_Vector fy, SUNMatrix jacobian, void* self,
                               N_Vector, N_Vector, N_Vector);
  static int root_callback(Real t, N_Vector y, Real* values, void* self);

  void create_cvode();
  void release() noexcept;
  void check_setup(int flag, const char* call) const;
  void start_segment(double t);
  void finish_segment();
  [[noreturn]] void throw_solver_failure(int flag, double t);
  [[noreturn]] void throw_callback_exception();
  Eigen::Map<Eigen::VectorXd> state_vector() {
    return Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(y_), state_size_);
  }

  std::shared_ptr<const OdeModel> model_;
  SimulatorSettings settings_;
  SimulatorStats stats_;
  int state_size_ = 0;
  int input_size_ = 0;
  int switching_count_ = 0;

  // Read by the callbacks during a CVode() call.
  Eigen::VectorXd input_;
  int mode_ = 0;

  Eigen::VectorXi directions_;
  Eigen::VectorXi fired_;
  // CVODE counters as read right after the current segment's CVodeReInit.
  long segment_base_steps_ = 0;
  long segment_base_error_test_failures_ = 0;
  long segment_base_convergence_failures_ = 0;
  std::exception_ptr callback_exception_;
  std::string callback_problem_;
  sundials_compat::ErrorCapture errors_;

  SUNContext context_ = nullptr;
  N_Vector y_ = nullptr;
  SUNMatrix jacobian_ = nullptr;
  SUNLinearSolver linear_solver_ = nullptr;
  void* cvode_ = nullptr;
};

// CVodeGetReturnFlagName returns a string it allocated with malloc, for the caller to free
// (SUNDIALS 6 and 7): found by LeakSanitizer.
static std::string return_flag_name(int flag) {
  char* name = CVodeGetReturnFlagName(flag);
  const std::string copy = name ? name : "";
  std::free(name);
  return copy;
}

void ZohSimulator::Impl::check_setup(int flag, const char* call) const {
  if (flag < 0) {
    const std::string name = return_flag_name(flag);
    std::string message = std::string("ZohSimulator: ") + call + " failed with " +
                          (name.empty() ? "an unknown flag" : name);
    if (!errors_.last_error.empty()) message += ": " + errors_.last_error;
    throw SimulationError(SimulationError::Kind::kSolverFailure, message, name, flag);
  }
}

void ZohSimulator::Impl::create_cvode() {
  if (sundials_compat::create_context(&context_) != 0 || context_ == nullptr) {
    throw SimulationError(SimulationError::Kind::kSolverFailure,
                          "ZohSimulator: SUNContext_Create failed");
  }
  y_ = N_VNew_Serial(state_size_, context_);
  jacobian_ = SUNDenseMatrix(state_size_, state_size_, context_);
  if (y_ == nullptr || jacobian_ == nullptr) {
    throw SimulationError(SimulationError::Kind::kSolverFailure,
                          "ZohSimulator: allocating the SUNDIALS vector/matrix failed");
  }
  linear_solver_ = SUNLinSol_Dense(y_, jacobian_, context_);
  cvode_ = CVodeCreate(CV_BDF, context_);
  if (linear_solver_ == nullptr || cvode_ == nullptr) {
    throw SimulationError(SimulationError::Kind::kSolverFailure,
                          "ZohSimulator: creating the CVODE solver failed");
  }
  if (sundials_compat::capture_errors(context_, cvode_, &errors_) != 0) {
    throw SimulationError(SimulationError::Kind::kSolverFailure,
                          "ZohSimulator: installing the SUNDIALS error handler failed");
  }
  N_VConst(0.0, y_);
  check_setup(CVodeInit(cvode_, &Impl::rhs_callback, 0.0, y_), "CVodeInit");
  check_setup(CVodeSetUserData(cvode_, this), "CVodeSetUserData");
  check_setup(CVodeSStolerances(cvode_, settings_.rtol, settings_.atol), "CVodeSStolerances");
  check_setup(CVodeSetLinearSolver(cvode_, linear_solver_, jacobian_), "CVodeSetLinearSolver");
  check_setup(CVodeSetJacFn(cvode_, &Impl::jacobian_callback), "CVodeSetJacFn");
  check_setup(CVodeSetMaxOrd(cvode_, settings_.max_order), "CVodeSetMaxOrd");
  if (settings_.max_step > 0.0) {
    check_setup(CVodeSetMaxStep(cvode_, settings_.max_step), "CVodeSetMaxStep");
  }
  // "t + h = t" warnings would only restate a failure that surfaces as an error anyway.
  check_setup(CVodeSetMaxHnilWarns(cvode_, -1), "CVodeSetMaxHnilWarns");
  if (switching_count_ > 0) {
    check_setup(CVodeRootInit(cvode_, switching_count_, &Impl::root_callback), "CVodeRootInit");
    // A switch projects the state onto the surface, so a switching function that is exactly
    // zero at a restart is expected, not a modelling error.
    check_setup(CVodeSetNoInactiveRootWarn(cvode_), "CVodeSetNoInactiveRootWarn");
  }
}

void ZohSimulator::Impl::release() noexcept {
  if (cvode_ != nullptr) CVodeFree(&cvode_);
  if (linear_solver_ != nullptr) SUNLinSolFree(linear_solver_);
  if (jacobian_ != nullptr) SUNMatDestroy(jacobian_);
  if (y_ != nullptr) N_VDestroy(y_);
  if (context_ != nullptr) SUNContext_Free(&context_);
  cvode_ = nullptr;
  linear_solver_ = nullptr;
  jacobian_ = nullptr;
  y_ = nullptr;
  context_ = nullptr;
}

int ZohSimulator::Impl::rhs_callback(Real /*t*/, N_Vector y, N_Vector ydot, void* self_pointer) {
  auto* self = static_cast<Impl*>(self_pointer);
  try {
    const Eigen::Map<const Eigen::VectorXd> x(N_VGetArrayPointer(y), self->state_size_);
    Eigen::Map<Eigen::VectorXd> xdot(N_VGetArrayPointer(ydot), self->state_size_);
    ++self->stats_.rhs_evals;
    self->model_->rhs(self->mode_, x, self->input_, xdot);
    // Recoverable: CVODE retries with a smaller step, and reports CV_REPTD_RHSFUNC_ERR /
    // CV_FIRST_RHSFUNC_ERR if the model keeps producing non-finite values.
    if (!xdot.allFinite()) {
      self->callback_problem_ = "the right-hand side is not finite at x = " + format_vector(x);
      return 1;
    }
    return 0;
  } catch (...) {
    self->callback_exception_ = std::current_exception();
    return -1;
  }
}

int ZohSimulator::Impl::jacobian_callback(Real /*t*/, N_Vector y, N_Vector /*fy*/,
                                          SUNMatrix jacobian, void* self_pointer, N_Vector,
                                          N_Vector, N_Vector) {
  auto* self = static_cast<Impl*>(self_pointer);
  try {
    const Eigen::Map<const Eigen::VectorXd> x(N_VGetArrayPointer(y), self->state_size_);
    // SUNDIALS dense matrices are column-major with leading dimension = rows, like Eigen's.
    Eigen::Map<Eigen::MatrixXd> dfdx(SUNDenseMatrix_Data(jacobian), self->state_size_,
                                     self->state_size_);
    ++self->stats_.jac_evals;
    self->model_->state_jacobian(self->mode_, x, self->input_, dfdx);
    if (!dfdx.allFinite()) {
      self->callback_problem_ = "the Jacobian is not finite at x = " + format_vector(x);
      return 1;
    }
    return 0;
  } catch (...) {
    self->callback_exception_ = std::current_exception();
    return -1;
  }
}

int ZohSimulator::Impl::root_callback(Real /*t*/, N_Vector y, Real* values,
                                      void* self_pointer) {
  auto* self = static_cast<Impl*>(self_pointer);
  try {
    const Eigen::Map<const Eigen::VectorXd> x(N_VGetArrayPointer(y), self->state_size_);
    Eigen::Map<Eigen::VectorXd> g(values, self->switching_count_);
    ++self->stats_.root_evals;
    self->model_->switching_functions(self->mode_, x, self->input_, g);
    if (!g.allFinite()) {
      self->callback_problem_ = "a switching function is not finite at x = " + format_vector(x);
      return -1;
    }
    return 0;
  } catch (...) {
    self->callback_exception_ = std::current_exception();
    return -1;
  }
}

void ZohSimulator::Impl::start_segment(double t) {
  check_setup(CVodeReInit(cvode_, t, y_), "CVodeReInit");
  if (switching_count_ > 0) {
    model_->switching_directions(mode_, directions_);
    check_setup(CVodeSetRootDirection(cvode_, directions_.data()), "CVodeSetRootDirection");
  }
  CVodeGetNumSteps(cvode_, &segment_base_steps_);
  CVodeGetNumErrTestFails(cvode_, &segment_base_error_test_failures_);
  CVodeGetNumNonlinSolvConvFails(cvode_, &segment_base_convergence_failures_);
}

void ZohSimulator::Impl::finish_segment() {
  long steps = 0, error_test_failures = 0, convergence_failures = 0;
  CVodeGetNumSteps(cvode_, &steps);
  CVodeGetNumErrTestFails(cvode_, &error_test_failures);
  CVodeGetNumNonlinSolvConvFails(cvode_, &convergence_failures);
  stats_.steps += steps - segment_base_steps_;
  stats_.error_test_failures += error_test_failures - segment_base_error_test_failures_;
  stats_.nonlinear_convergence_failures +=
      convergence_failures - segment_base_convergence_failures_;
  segment_base_steps_ = steps;
  segment_base_error_test_failures_ = error_test_failures;
  segment_base_convergence_failures_ = convergence_failures;
}

void ZohSimulator::Impl::throw_callback_exception() {
  std::exception_ptr pending = std::exchange(callback_exception_, nullptr);
  std::rethrow_exception(pending);
}

void ZohSimulator::Impl::throw_solver_failure(int flag, double t) {
  finish_segment();
  stats_.final_mode = mode_;
  if (callback_exception_) throw_callback_exception();
  const std::string name = return_flag_name(flag);
  const std::string flag_name = name.empty() ? "CV_UNRECOGNIZED_ERR" : name;
  std::ostringstream message;
  message.precision(17);
  message << "ZohSimulator: CVODE failed with " << flag_name << " (" << flag << ") at t = " << t
          << " s into the interval, in mode '" << model_->mode_name(mode_) << "' of model '"
          << model_->name() << "'";
  if (!errors_.last_error.empty()) message << ": " << errors_.last_error;
  if (!callback_problem_.empty()) message << " (" << callback_problem_ << ")";
  const Eigen::VectorXd state = state_vector();
  message << "; state there = " << format_vector(state) << "; rtol = " << settings_.rtol
          << ", atol = " << settings_.atol << ", steps in this call = " << stats_.steps;
  throw SimulationError(SimulationError::Kind::kSolverFailure, message.str(), flag_name, flag, t,
                        state);
}

void ZohSimulator::Impl::run(const Eigen::VectorXd& x0, const Eigen::VectorXd& u,
                             const double* times, std::size_t count, Eigen::MatrixXd& states) {
  stats_ = SimulatorStats{};
  if (x0.size() != state_size_) {
    throw bad_argument("x0 has " + std::to_string(x0.size()) + " entries, model '" +
                       model_->name() + "' has " + std::to_string(state_size_) + " states");
  }
  if (u.size() != input_size_) {
    throw bad_argument("u has " + std::to_string(u.size()) + " entries, model '" +
                       model_->name() + "' has " + std::to_string(input_size_) + " inputs");
  }
  if (!x0.allFinite()) throw bad_argument("x0 is not finite: " + format_vector(x0));
  if (!u.allFinite()) throw bad_argument("u is not finite: " + format_vector(u));
  for (std::size_t i = 0; i < count; ++i) {
    if (!std::isfinite(times[i]) || times[i] < 0.0) {
      throw bad_argument("times[" + std::to_string(i) + "] = " + std::to_string(times[i]) +
                         " is not a finite time >= 0");
    }
    if (i > 0 && times[i] < times[i - 1]) {
      throw bad_argument("times must be nondecreasing, but times[" + std::to_string(i) +
                         "] < times[" + std::to_string(i - 1) + "]");
    }
  }

  states.resize(static_cast<Eigen::Index>(count), state_size_);
  input_ = u;
  errors_.clear();
  callback_problem_.clear();
  callback_exception_ = nullptr;

  Eigen::Map<Eigen::VectorXd> y = state_vector();
  y = x0;
  mode_ = model_->initial_mode(x0, u);
  if (mode_ < 0 || mode_ >= model_->mode_count()) {
    throw bad_argument("model '" + model_->name() + "' chose the invalid initial mode " +
                       std::to_string(mode_));
  }
  stats_.initial_mode = mode_;
  double t = 0.0;
  start_segment(t);

  for (std::size_t i = 0; i < count; ++i) {
    const double t_out = times[i];
    while (t < t_out) {
      // A switch can land within rounding of t_out; CVODE refuses such a step (CV_TOO_CLOSE)
      // and the state cannot change over it, so the switch state is the state at t_out.
      if (t_out - t <= 4 * std::numeric_limits<double>::epsilon() * std::max(t, t_out)) break;
      long segment_steps = 0;
      CVodeGetNumSteps(cvode_, &segment_steps);
      const long used = stats_.steps + (segment_steps - segment_base_steps_);
      const long budget = settings_.max_steps_per_interval - used;
      // CVODE treats mxstep = 0 as "default 500", so an exhausted budget is caught here.
      if (budget < 1) throw_solver_failure(CV_TOO_MUCH_WORK, t);
      check_setup(CVodeSetMaxNumSteps(cvode_, budget), "CVodeSetMaxNumSteps");

      Real t_reached = t;
      const int flag = CVode(cvode_, t_out, y_, &t_reached, CV_NORMAL);
      if (flag < 0) throw_solver_failure(flag, t_reached);
      if (callback_exception_) throw_callback_exception();
      t = t_reached;
      if (flag == CV_ROOT_RETURN) {
        check_setup(CVodeGetRootInfo(cvode_, fired_.data()), "CVodeGetRootInfo");
        finish_segment();
        ++stats_.mode_switches;
        if (stats_.mode_switches > settings_.max_mode_switches_per_interval) {
          stats_.final_mode = mode_;
          std::ostringstream message;
          message.precision(17);
          message << "ZohSimulator: more than " << settings_.max_mode_switches_per_interval
                  << " mode switches in one interval (chattering?) at t = " << t
                  << " s, in mode '" << model_->mode_name(mode_) << "' of model '"
                  << model_->name() << "', state " << format_vector(y);
          throw SimulationError(SimulationError::Kind::kTooManyModeSwitches, message.str(),
                                "", 0, t, y);
        }
        const int next = model_->mode_after_switch(mode_, fired_, input_, y);
        if (next < 0 || next >= model_->mode_count() || !y.allFinite()) {
          throw SimulationError(SimulationError::Kind::kSolverFailure,
                                "ZohSimulator: model '" + model_->name() +
                                    "' returned an invalid mode or state at a switch",
                                "", 0, t, y);
        }
        mode_ = next;
        start_segment(t);
      }
    }
    states.row(static_cast<Eigen::Index>(i)) = y.transpose();
  }
  finish_segment();
  stats_.final_mode = mode_;
}

// ---------------------------------------------------------------------------------------------

ZohSimulator::ZohSimulator(std::shared_ptr<const OdeModel> model, SimulatorSettings settings)
    : impl_(std::make_unique<Impl>(std::move(model), settings)) {}

ZohSimulator::~ZohSimulator() = default;
ZohSimulator::ZohSimulator(ZohSimulator&&) noexcept = default;
ZohSimulator& ZohSimulator::operator=(ZohSimulator&&) noexcept = default;

int ZohSimulator::state_size() const { return impl_->state_size(); }
int ZohSimulator::input_size() const { return impl_->input_size(); }
const OdeModel& ZohSimulator::model() const { return impl_->model(); }
const SimulatorSettings& ZohSimulator::settings() const { return impl_->settings(); }
const SimulatorStats& ZohSimulator::last_stats() const { return impl_->stats(); }

Eigen::MatrixXd ZohSimulator::simulate(const Eigen::VectorXd& x0, const Eigen::VectorXd& u,
                                       const std::vector<double>& times) {
  Eigen::MatrixXd states;
  impl_->run(x0, u, times.data(), times.size(), states);
  return states;
}

Eigen::VectorXd ZohSimulator::advance(const Eigen::VectorXd& x0, const Eigen::VectorXd& u,
                                      double dt) {
  Eigen::MatrixXd states;
  impl_->run(x0, u, &dt, 1, states);
  return states.row(0).transpose();
}

}  // namespace pinnpid
