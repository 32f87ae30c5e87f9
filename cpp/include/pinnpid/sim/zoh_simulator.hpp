// CVODE ground truth: advances an OdeModel over one zero-order-hold interval (input held
// constant) and returns the state at requested times inside it.
//
// Method: BDF (orders 1..5) with Newton iterations on a dense matrix, dense direct linear
// solver and the model's analytic Jacobian. The CVODE memory is created once per simulator and
// re-initialised (CVodeReInit) at every interval start, because closed-loop runs call advance()
// thousands of times.
//
// Hybrid models (the manipulator's joint-2 Coulomb friction, see two_link_manipulator.hpp):
// each interval starts in model.initial_mode(x0, u). CVODE integrates that mode's smooth
// right-hand side and watches its switching functions (root finding, with per-function
// crossing directions). At a root the model picks the next mode (and projects the state onto
// the switching surface), and CVODE is re-initialised there. More than
// max_mode_switches_per_interval switches in one call is an error (a Zeno-like chattering
// model), never a silently truncated trajectory. Observed on the manipulator: the paper's fixed
// PID from [-2, 1.5, 0, 0], 60 s at rtol 1e-10, takes ~180 steps per 0.2 s interval and 2 mode
// switches in total (joint 2 comes to rest and stays stuck once the loop has settled); the
// NKFB22 grid sees at most 4 switches per 0.25 s interval. The hybrid solution agrees with
// CVODE on a tanh(dbeta / 1e-7) regularisation of the sign term to ~3e-7 (tests).
//
// Errors: every failure throws SimulationError: wrong sizes, non-finite x0/u, negative or
// decreasing times, invalid settings, any negative CVODE flag (too much work, too much accuracy
// requested, repeated error-test or convergence failures, a model producing non-finite values)
// and too many mode switches. The message names the CVODE flag and repeats CVODE's own text.
//
// A ZohSimulator is not thread-safe; use one per thread. SUNDIALS 6.x and 7.x both work.
#pragma once

#include <Eigen/Core>

#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "pinnpid/sim/ode_model.hpp"

namespace pinnpid {

struct SimulatorSettings {
  // Relative and absolute tolerance of CVODE's local error test (scalar, all components).
  double rtol = 1e-10;
  double atol = 1e-12;
  // Internal steps allowed for one simulate()/advance() call, over all its modes (CVODE's
  // mxstep, re-budgeted per call). A 0.2 s interval of the manipulator at the default
  // tolerances takes a few hundred steps.
  long max_steps_per_interval = 100000;
  // Mode switches allowed in one simulate()/advance() call before it is declared chattering.
  // A settled stick/slip loop sees a handful per interval.
  int max_mode_switches_per_interval = 1000;
  // Highest BDF order (1..5).
  int max_order = 5;
  // Upper bound on the internal step size in seconds; 0 = none.
  double max_step = 0.0;
};

struct SimulatorStats {
  long steps = 0;            // internal CVODE steps
  long rhs_evals = 0;        // right-hand-side evaluations by CVODE
  long jac_evals = 0;        // analytic Jacobian evaluations
  long root_evals = 0;       // switching-function evaluations
  long error_test_failures = 0;
  long nonlinear_convergence_failures = 0;
  long mode_switches = 0;    // mode changes inside the call (not counting the initial mode)
  int initial_mode = 0;
  int final_mode = 0;
};

class SimulationError : public std::runtime_error {
 public:
  enum class Kind {
    kBadArgument,          // sizes, non-finite inputs, times, settings
    kSolverFailure,        // a negative CVODE flag
    kTooManyModeSwitches,  // max_mode_switches_per_interval exceeded
  };

  SimulationError(Kind kind, const std::string& message, std::string flag_name = {},
                  int flag = 0,
                  double time = std::numeric_limits<double>::quiet_NaN(),
                  Eigen::VectorXd state = {});

  Kind kind() const noexcept { return kind_; }
  // CVODE's flag name (e.g. "CV_TOO_MUCH_WORK") and value; empty / 0 when not from CVODE.
  const std::string& flag_name() const noexcept { return flag_name_; }
  int flag() const noexcept { return flag_; }
  // Time (from the interval start) and state where it failed; NaN / empty for bad arguments.
  double time() const noexcept { return time_; }
  const Eigen::VectorXd& state() const noexcept { return state_; }

 private:
  Kind kind_;
  std::string flag_name_;
  int flag_;
  double time_;
  Eigen::VectorXd state_;
};

class ZohSimulator {
 public:
  ZohSimulator(std::shared_ptr<const OdeModel> model, SimulatorSettings settings = {});

  // Wraps a plant class through PlantOdeModel.
  template <class Plant, std::enable_if_t<is_plant_v<Plant>, int> = 0>
  explicit ZohSimulator(const Plant& plant, SimulatorSettings settings = {})
      : ZohSimulator(make_ode_model(plant), settings) {}

  ~ZohSimulator();
  // A moved-from simulator may only be destroyed or assigned to.
  ZohSimulator(ZohSimulator&&) noexcept;
  ZohSimulator& operator=(ZohSimulator&&) noexcept;
  ZohSimulator(const ZohSimulator&) = delete;
  ZohSimulator& operator=(const ZohSimulator&) = delete;

  int state_size() const;
  int input_size() const;
  const OdeModel& model() const;
  const SimulatorSettings& settings() const;

  // The state at each time in `times` (seconds from the interval start, nondecreasing, >= 0)
  // starting from x0 with u held: rows = times, cols = state_size().
  Eigen::MatrixXd simulate(const Eigen::VectorXd& x0, const Eigen::VectorXd& u,
                           const std::vector<double>& times);

  // The state after dt seconds (dt >= 0).
  Eigen::VectorXd advance(const Eigen::VectorXd& x0, const Eigen::VectorXd& u, double dt);

  // Counters of the most recent simulate()/advance() call (also after it threw).
  const SimulatorStats& last_stats() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace pinnpid
