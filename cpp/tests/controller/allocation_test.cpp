// Zero heap allocations in AdaptivePid::step() after construction (and in reset() and cost()),
// for both committed models, double and float, and both on the runtime-sized CapacityMlp, every gain schedule, with and without the
// barrier, timed and deterministic, with Adam and with L-BFGS, with and without the state estimator, with the PID block's
// setpoint weights, derivative filter, angle wrap-around, back-calculation anti-windup, output rate limit, error
// deadband, feed-forward, external gains and manual mode, including every fallback
// path (the out-of-domain switch to fallback_gains among them). Counted by
// support/allocation_counter.hpp (operator new, malloc family, Eigen's own guard).
#include "support/allocation_counter.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>

#include "controller_test_support.hpp"
#include "pinnpid/capacity_mlp.hpp"

namespace {

using allocation_counter::AllocationWindow;
using pinnpid::GainSchedule;

// Closed loop on the model itself (the next state is the predicted one), with a reference step
// half way and every kind of bad input on the way; with `pid_block`, also feed-forward, a
// manual phase and externally supplied gains.
template <class Controller>
void run_steps(Controller& controller, typename Controller::State x, typename Controller::State target,
               bool pid_block = false) {
  using State = typename Controller::State;
  using Scalar = typename Controller::Scalar;
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  // Fixed capacity, also for the runtime-sized controller: no heap.
  pinnpid::detail::CapacityMatrix<Scalar, Controller::kStateSize, Controller::kMaxHorizon + 1, Controller::kMaxStateSize,
                                  Controller::kMaxHorizon + 1>
      reference(controller.state_size(), Controller::kMaxHorizon + 1);
  reference.setZero();
  for (int k = 0; k < 24; ++k) {
    if (k == 12) reference.colwise() = target;
    State measured = x;
    if (k == 5) measured(0) = nan;                                    // sensor dropout
    if (k == 8) measured(0) = Scalar(50);                             // far outside the training box
    auto window = reference;
    if (k == 15) window(0, 3) = std::numeric_limits<Scalar>::infinity();  // broken reference
    if (pid_block) {
      if (k == 3) controller.set_feedforward(Controller::InputVector::Constant(controller.input_size(), Scalar(0.05)));
      if (k == 10) controller.set_manual(Controller::InputVector::Constant(controller.input_size(), Scalar(0.1)));
      if (k == 13) controller.set_automatic();
      if (k == 18) controller.set_gains(controller.settings().gain_upper, true);
    }
    const auto& result = controller.step(measured, window);
    if (!result.input.allFinite()) ADD_FAILURE() << "non-finite input at step " << k;
    if (k != 5 && k != 8) x = controller.predicted_state(1);
  }
  controller.reset();
}

template <class Model, class Settings, class Constraint = pinnpid::NoGainConstraint>
void expect_allocation_free(const Model& model, Settings settings, typename Settings::StateVector x0,
                            typename Settings::StateVector target, const char* what) {
  for (GainSchedule schedule : {GainSchedule::kHeld, GainSchedule::kPerStep, GainSchedule::kOneStepAhead}) {
    for (int variant = 0; variant < 7; ++variant) {
      const bool deterministic = variant != 1;
      settings.gain_schedule = schedule;
      settings.deterministic = deterministic;
      // With the state estimator and its model bias (variant 6: learnt from the measurements).
      settings.estimator.enabled = variant == 2 || variant == 6;
      settings.estimator.model_bias_from_measurements = variant == 6;
      // With the terms beyond the paper: input rate, Theta towards the last gains, smoothness,
      // the pseudo-Huber error penalty.
      settings.input_rate_weight.setConstant(variant == 3 ? 1 : 0);
      settings.error_penalty_width.setConstant(variant == 3 ? 0.1f : 0.0f);
      settings.gain_regularization = variant == 3 ? pinnpid::GainRegularization::kTowardsLastGains
                                                  : pinnpid::GainRegularization::kTowardsZero;
      settings.gain_smoothness_weight = variant == 3 ? 0.1f : 0.0f;
      settings.estimator.state_gain.setConstant(0.5);
      settings.estimator.disturbance_gain.setConstant(0.1);
      settings.estimator.model_bias_gain.setConstant(0.1);
      // Variant 6 with the bias's change detector and its clipped samples too, variant 2 with the
      // detector gated by the measurement monitor.
      settings.estimator.model_bias_fast_gain.setConstant(variant == 2 || variant == 6 ? 0.5f : 0.0f);
      settings.estimator.model_bias_jump_needs_flag = variant == 2;
      settings.estimator.model_bias_clipped = variant == 6;
      settings.estimator.model_bias_running_mean = variant == 2;
      settings.estimator.estimate_restart = variant == 2 || variant == 6;
      // Variant 6 distrusts the model after a few flagged steps (the dropout, the far measurement).
      settings.estimator.model_distrust_share = variant == 6 ? 0.3f : 0.0f;
      settings.estimator.model_distrust_steps = 2;
      // The PID block: setpoint weights, the gain-weighted integral, and feed-forward, manual mode
      // and external gains below.
      settings.setpoint_weight.setConstant(variant == 4 ? 0.5f : 1.0f);
      settings.derivative_setpoint_weight.setConstant(variant == 4 ? 0.0f : 1.0f);
      settings.derivative_filter_time = variant == 4 ? 0.5f : 0.0f;
      settings.angle_wraparound(0) = variant == 4;
      settings.integral_form = variant == 4 ? pinnpid::IntegralForm::kGainWeighted : pinnpid::IntegralForm::kErrorIntegral;
      // Variant 5: back-calculation anti-windup, the output rate limit, the error deadband,
      // a one-sided box on the error integral
      settings.anti_windup_strategy = variant == 5 ? pinnpid::AntiWindupStrategy::kBackCalculation
                                                   : pinnpid::AntiWindupStrategy::kConditionalIntegration;
      settings.tracking_time_constant = 0.5f;
      settings.input_rate_limit.setConstant(variant == 5 ? 0.05f : std::numeric_limits<float>::infinity());
      settings.error_deadband.setConstant(variant == 5 ? 0.01f : 0.0f);
      settings.integral_lower.setConstant(variant == 5 ? -0.05f : -std::numeric_limits<float>::infinity());
      settings.integral_upper.setConstant(std::numeric_limits<float>::infinity());
      // and the out-of-domain switch to fallback gains (the gain box's centre).
      if (variant == 5) {
        settings.fallback_gains = (settings.gain_lower + settings.gain_upper) * typename Settings::StateVector::Scalar(0.5);
      } else {
        settings.fallback_gains.resize(0);
      }
      // The odd variants (the timed one among them) minimise with L-BFGS, the even ones with Adam.
      settings.optimiser = variant % 2 == 1 ? pinnpid::Optimiser::kLbfgs : pinnpid::Optimiser::kAdam;
      settings.max_iterations = 10;
      settings.budget_us = 2000.0;
      using Controller = pinnpid::AdaptivePid<decltype(model.net), 20, Constraint>;
      auto controller = std::make_unique<Controller>(model.net, settings);  // setup: may allocate
      run_steps(*controller, x0, target, variant >= 4);  // warm up caches outside the window
      AllocationWindow window;
      run_steps(*controller, x0, target, variant >= 4);
      window.stop();
      EXPECT_EQ(window.operator_new_calls(), 0) << what << " schedule " << static_cast<int>(schedule) << " variant " << variant;
      EXPECT_EQ(window.malloc_calls(), 0) << what << " schedule " << static_cast<int>(schedule) << " variant " << variant;
      EXPECT_EQ(window.eigen_violations(), 0) << what << " schedule " << static_cast<int>(schedule) << " variant " << variant;
    }
  }
}

template <typename Scalar>
void manipulator_case(const char* what) {
  const auto model = pinnpid_test::load_manipulator<Scalar>();
  using State = Eigen::Matrix<Scalar, 4, 1>;
  expect_allocation_free(model, pinnpid_test::manipulator_settings(model), State(-2.0, 1.5, 0.0, 0.0),
                         State(1.0, 0.0, 0.0, 0.0), what);
}

template <typename Scalar>
void msd_case(const char* what) {
  const auto model = pinnpid_test::load_msd<Scalar>();
  using State = Eigen::Matrix<Scalar, 2, 1>;
  expect_allocation_free(model, pinnpid_test::msd_settings(model), State(-0.7, 0.0), State(0.3, 0.0), what);
  expect_allocation_free<decltype(model), decltype(pinnpid_test::msd_settings(model)), pinnpid_test::MsdBarrier>(
      model, pinnpid_test::msd_settings(model), State(-0.7, 0.0), State(0.3, 0.0), what);
}

// The runtime-sized model (CapacityMlp) on the committed files.
void capacity_cases() {
  using Net = pinnpid::CapacityMlp<double>;
  const auto arm = pinnpid::load_pinn_model<Net>(pinnpid_test::model_path("manipulator.pinn"));
  expect_allocation_free(arm, pinnpid_test::manipulator_settings(arm), Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0),
                         Eigen::Vector4d(1.0, 0.0, 0.0, 0.0), "manipulator runtime-sized");
  // The same controller type on the MSD (one instantiation: each costs ~15 s of compile time at
  // -O3 and more under the sanitizers; the barrier on runtime sizes is in capacity_model_test).
  const auto msd = pinnpid::load_pinn_model<Net>(pinnpid_test::model_path("msd.pinn"));
  expect_allocation_free(msd, pinnpid_test::msd_settings(msd), Eigen::Vector2d(-0.7, 0.0), Eigen::Vector2d(0.3, 0.0),
                         "msd runtime-sized");
}

TEST(AdaptivePidAllocation, ManipulatorDoubleStepIsHeapFree) { manipulator_case<double>("manipulator double"); }
TEST(AdaptivePidAllocation, RuntimeSizedModelStepIsHeapFree) { capacity_cases(); }
TEST(AdaptivePidAllocation, ManipulatorFloatStepIsHeapFree) { manipulator_case<float>("manipulator float"); }
TEST(AdaptivePidAllocation, MsdDoubleStepIsHeapFree) { msd_case<double>("msd double"); }
TEST(AdaptivePidAllocation, MsdFloatStepIsHeapFree) { msd_case<float>("msd float"); }

// The counter itself works: a heap allocation inside the window is seen.
TEST(AdaptivePidAllocation, CounterSeesAnAllocation) {
  AllocationWindow window;
  auto p = std::make_unique<double[]>(16);
  window.stop();
  EXPECT_GE(window.operator_new_calls() + window.malloc_calls(), 1);
  p[0] = 1.0;
}

}  // namespace
