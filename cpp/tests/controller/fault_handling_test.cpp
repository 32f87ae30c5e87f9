// Bad input and faults: every documented StepStatus fallback, the input always finite and
// inside U, settings errors, determinism, the injected clock, anti-windup, the constraint.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "controller_test_support.hpp"
#include "support/exact_msd_flow.hpp"

namespace {

using pinnpid::StepStatus;
using pinnpid::Termination;
using Manipulator = pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>>;
using Msd = pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>>;

using pinnpid_test::manipulator_model;
using pinnpid_test::msd_model;

Manipulator::Settings manipulator_settings() {
  auto s = pinnpid_test::manipulator_settings(manipulator_model());
  s.deterministic = true;
  s.max_iterations = 20;
  return s;
}

template <class Result, class Box>
void expect_admissible(const Result& result, const Box& box) {
  ASSERT_TRUE(result.input.allFinite());
  EXPECT_TRUE(box.contains(result.input)) << result.input.transpose();
}

TEST(AdaptivePidFaults, NonFiniteMeasurementHoldsTheLastInputAndState) {
  auto settings = manipulator_settings();
  settings.anti_windup = false;  // so that the integral below is the plain trapezoid
  Manipulator controller(manipulator_model().net, settings);
  const Eigen::Vector4d x(-0.5, 0.4, 0.1, 0.0);
  const Eigen::Vector4d reference = Eigen::Vector4d::Zero();
  const Eigen::Vector2d first = controller.step(x, reference).input;
  const Eigen::Vector4d integral = controller.integral_error();
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    Eigen::Vector4d broken = x;
    broken(2) = bad;
    const auto& result = controller.step(broken, reference);
    EXPECT_EQ(result.status, StepStatus::kNonFiniteMeasurement);
    EXPECT_EQ(result.termination, Termination::kSkipped);
    EXPECT_EQ(result.iterations, 0);
    EXPECT_EQ(result.input, first);
    expect_admissible(result, settings.input_box);
    EXPECT_EQ(controller.integral_error(), integral);
  }
  // Recovery: the next finite sample integrates over the whole gap (3 intervals).
  const Eigen::Vector4d later(-0.4, 0.3, 0.1, 0.0);
  const auto& recovered = controller.step(later, reference);
  EXPECT_NE(recovered.termination, Termination::kSkipped);
  const Eigen::Vector4d expected = integral + 0.5 * 3 * settings.dt * ((reference - x) + (reference - later));
  EXPECT_LT((controller.integral_error() - expected).cwiseAbs().maxCoeff(), 1e-14);
}

TEST(AdaptivePidFaults, FirstStepWithoutMeasurementAppliesTheInitialInput) {
  auto settings = manipulator_settings();
  settings.initial_input << 0.1, -0.2;
  Manipulator controller(manipulator_model().net, settings);
  const auto& result = controller.step(Eigen::Vector4d::Constant(std::numeric_limits<double>::quiet_NaN()),
                                       Eigen::Vector4d::Zero());
  EXPECT_EQ(result.status, StepStatus::kNonFiniteMeasurement);
  EXPECT_EQ(result.input, settings.initial_input);
}

TEST(AdaptivePidFaults, NonFiniteReferenceIsReplacedAndReported) {
  Manipulator controller(manipulator_model().net, manipulator_settings());
  Manipulator clean(manipulator_model().net, manipulator_settings());
  const Eigen::Vector4d x(-0.5, 0.4, 0.1, 0.0);
  Eigen::Matrix<double, 4, 21> reference = Eigen::Matrix<double, 4, 21>::Zero();
  reference.row(0).setConstant(0.2);
  Eigen::Matrix<double, 4, 21> broken = reference;
  broken(0, 7) = std::numeric_limits<double>::quiet_NaN();
  broken(1, 0) = -std::numeric_limits<double>::infinity();
  const auto& result = controller.step(x, broken);
  EXPECT_EQ(result.status, StepStatus::kNonFiniteReference);
  EXPECT_TRUE(result.has(StepStatus::kIterationLimit));
  EXPECT_EQ(result.iterations, 20);
  expect_admissible(result, controller.settings().input_box);
  // Column 7 takes column 6's value (the same as the clean window); row 1 of column 0 takes
  // the measured beta (no reference seen yet), which changes the problem.
  broken(0, 7) = reference(0, 6);
  broken(1, 0) = x(1);
  const auto& expected = clean.step(x, broken);
  EXPECT_EQ(result.input, expected.input);
}

TEST(AdaptivePidFaults, MeasurementOutsideTheTrainingBoxFallsBackToHeldGains) {
  const auto settings = manipulator_settings();
  Manipulator controller(manipulator_model().net, settings);
  const Eigen::Vector4d reference = Eigen::Vector4d::Zero();
  const auto gains = controller.step(Eigen::Vector4d(-0.5, 0.4, 0.1, 0.0), reference).gains;
  // dalpha = 4 rad/s: the box is [-2.5, 2.5] widened by 5 % of its width, 0.25.
  const Eigen::Vector4d outside(-0.4, 0.3, 4.0, 0.0);
  const Eigen::Vector4d integral = controller.integral_error();
  const auto& result = controller.step(outside, reference);
  EXPECT_EQ(result.status, StepStatus::kMeasurementOutOfDomain);
  EXPECT_EQ(result.termination, Termination::kSkipped);
  EXPECT_EQ(result.gains, gains);
  expect_admissible(result, settings.input_box);
  // The PID law with the held gains on the measured error (e_deri from the measured errors).
  const Eigen::Vector4d e = reference - outside;
  const Eigen::Vector4d e_before = reference - Eigen::Vector4d(-0.5, 0.4, 0.1, 0.0);
  const Eigen::Vector4d de = (e - e_before) / settings.dt;
  const Eigen::Vector4d ei = controller.integral_error();
  EXPECT_NE(ei, integral);  // the controller state advanced
  for (int i = 0; i < 2; ++i) {
    const double v = gains(i) * e(i) + gains(2 + i) * ei(i) + gains(4 + i) * de(i);
    EXPECT_DOUBLE_EQ(result.input(i), std::clamp(v, -0.48, 0.48));
  }
}

// With fallback_gains the out-of-domain step switches to them without a bump (the integral
// back-calculated so that the PID law gives the last input), they become the warm start, the
// next out-of-domain step runs the PID law with them, and they hold until the state is back
// inside the training box itself; frozen gains are kept.
TEST(AdaptivePidFaults, MeasurementOutsideTheTrainingBoxSwitchesBumplesslyToTheFallbackGains) {
  auto settings = manipulator_settings();
  settings.fallback_gains.resize(6);
  settings.fallback_gains << 1.0, 0.8, 0.5, 0.4, 0.6, 0.3;
  Manipulator controller(manipulator_model().net, settings);
  const Eigen::Vector4d reference = Eigen::Vector4d::Zero();
  const Eigen::Vector2d before = controller.step(Eigen::Vector4d(-0.5, 0.4, 0.1, 0.0), reference).input;
  const Eigen::Vector4d outside(-0.4, 0.3, 4.0, 0.0);
  const auto& switched = controller.step(outside, reference);
  EXPECT_EQ(switched.status, StepStatus::kMeasurementOutOfDomain);
  EXPECT_EQ(switched.gains, settings.fallback_gains);
  // Bumpless: only the rounding of e_int + (u - v) / Ki and Ki e_int (a few ulps of |u| <= 0.48).
  EXPECT_LT((switched.input - before).cwiseAbs().maxCoeff(), 1e-14) << switched.input.transpose() << " against "
                                                                     << before.transpose();
  for (int k = 0; k < controller.horizon(); ++k) {
    EXPECT_EQ(controller.parameters().segment(k * 6, 6), settings.fallback_gains) << "warm start of gain vector " << k;
  }
  // The next out-of-domain step: the PID law with the fallback gains on the measured error.
  const Eigen::Vector4d farther(-0.3, 0.2, 4.5, 0.0);
  const auto& next = controller.step(farther, reference);
  EXPECT_EQ(next.status, StepStatus::kMeasurementOutOfDomain);
  const Eigen::Vector4d e = reference - farther;
  const Eigen::Vector4d de = (e - (reference - outside)) / settings.dt;
  const Eigen::Vector4d ei = controller.integral_error();
  const auto& f = settings.fallback_gains;
  for (int i = 0; i < 2; ++i) {
    EXPECT_DOUBLE_EQ(next.input(i), std::clamp(f(i) * e(i) + f(2 + i) * ei(i) + f(4 + i) * de(i), -0.48, 0.48));
  }
  // Hysteresis: dalpha = 2.6 rad/s lies in the widened box but not in the box [-2.5, 2.5]
  // itself, so the fallback holds; without it the same step adapts.
  const Eigen::Vector4d edge(-0.3, 0.2, 2.6, 0.0);
  EXPECT_EQ(controller.step(edge, reference).status, StepStatus::kMeasurementOutOfDomain);
  Manipulator fresh(manipulator_model().net, settings);
  EXPECT_GT(fresh.step(edge, reference).iterations, 0);
  // Back in the box the optimiser adapts again, from the fallback gains.
  const auto& back = controller.step(Eigen::Vector4d(-0.3, 0.2, 0.5, 0.0), reference);
  EXPECT_FALSE(back.faults & pinnpid::status_bit(StepStatus::kMeasurementOutOfDomain));
  EXPECT_GT(back.iterations, 0);
  EXPECT_NE(back.gains, settings.fallback_gains);
  expect_admissible(back, settings.input_box);

  // Frozen gains are the user's, not the model's: the fallback keeps them.
  Manipulator frozen(manipulator_model().net, settings);
  Eigen::Matrix<double, 6, 1> own;
  own << 2.0, 2.0, 1.0, 1.0, 1.0, 1.0;
  ASSERT_TRUE(frozen.set_gains(own, false));
  frozen.step(Eigen::Vector4d(-0.5, 0.4, 0.1, 0.0), reference);
  EXPECT_EQ(frozen.step(outside, reference).gains, own);
}

TEST(AdaptivePidFaults, PredictionLeavingTheTrainingBoxIsFlagged) {
  auto settings = manipulator_settings();
  // A narrow trusted domain, beta in [-0.3, 0.3] (+- 0.03): the arm starts inside it, at
  // beta = 0 with alpha = 0.4 moving at 2 rad/s, and the predicted beta swings out of it.
  settings.state_domain.lower << -3.2, -0.3, -2.5, -2.5;
  settings.state_domain.upper << 3.2, 0.3, 2.5, 2.5;
  Manipulator controller(manipulator_model().net, settings);
  const auto& result = controller.step(Eigen::Vector4d(0.4, 0.0, 2.0, 0.0), Eigen::Vector4d::Zero());
  EXPECT_EQ(result.status, StepStatus::kPredictionOutOfDomain);
  EXPECT_TRUE(result.has(StepStatus::kIterationLimit));
  EXPECT_EQ(result.iterations, 20);
  EXPECT_GT(result.predicted_states.row(1).head(result.horizon + 1).cwiseAbs().maxCoeff(), 0.33);
  expect_admissible(result, settings.input_box);
}

// A model that overflows to NaN away from the origin (standing in for a corrupt network).
struct OverflowingMsd {
  using Base = pinnpid_test::ExactMsdFlow<double>;
  using Scalar = double;
  static constexpr int kInputSize = 4;
  static constexpr int kOutputSize = 2;
  using Input = Base::Input;
  using Output = Base::Output;
  using Jacobian = Base::Jacobian;
  using Workspace = Base::Workspace;
  Base base;
  void forward(const Input& z, Output& y, Workspace& ws) const noexcept {
    base.forward(z, y, ws);
    if (std::fabs(z(1)) > 0.5) y.setConstant(std::numeric_limits<double>::quiet_NaN());
  }
  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J, Workspace& ws) const noexcept {
    base.forward_and_jacobian(z, y, J, ws);
    if (std::fabs(z(1)) > 0.5) y.setConstant(std::numeric_limits<double>::quiet_NaN());
  }
};

TEST(AdaptivePidFaults, NonFiniteModelOutputIsRejected) {
  const OverflowingMsd model;
  pinnpid::AdaptivePidSettings<double, 2, 1> settings;
  pinnpid_test::set_msd_weights(settings);
  settings.deterministic = true;
  settings.max_iterations = 10;
  pinnpid::AdaptivePid<OverflowingMsd> controller(model, settings);
  const Eigen::Vector2d reference(0.0, 0.0);
  const auto& good = controller.step(Eigen::Vector2d(0.1, 0.0), reference);
  ASSERT_EQ(good.status, StepStatus::kIterationLimit);
  const auto gains = good.gains;
  const auto& result = controller.step(Eigen::Vector2d(0.9, 0.0), reference);
  EXPECT_EQ(result.status, StepStatus::kNonFiniteInputRejected);
  EXPECT_EQ(result.gains, gains);
  expect_admissible(result, settings.input_box);
  EXPECT_LT(result.input(0), 0.0);  // the held PID pushes back towards the reference
}

TEST(AdaptivePidFaults, InputStaysAdmissibleForWildStatesAndReferences) {
  const auto settings = manipulator_settings();
  Manipulator controller(manipulator_model().net, settings);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_int_distribution<int> kind(0, 5);
  const double specials[] = {1e300, -1e300, std::numeric_limits<double>::quiet_NaN(),
                             std::numeric_limits<double>::infinity(), 0.0, 1e-300};
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::Vector4d x, r;
    for (int i = 0; i < 4; ++i) {
      x(i) = kind(rng) == 0 ? specials[kind(rng)] : 3.0 * unit(rng);
      r(i) = kind(rng) == 0 ? specials[kind(rng)] : 3.0 * unit(rng);
    }
    const auto& result = controller.step(x, r);
    expect_admissible(result, settings.input_box);
  }
}

TEST(AdaptivePidSettingsErrors, InconsistentSettingsAreRejectedWithAMessage) {
  auto settings = manipulator_settings();
  settings.gain_lower.resize(5);
  try {
    Manipulator controller(manipulator_model().net, settings);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("gain_lower and gain_upper need one entry per gain"), std::string::npos)
        << e.what();
  }
  settings = manipulator_settings();
  settings.horizon = 21;
  EXPECT_THROW(Manipulator(manipulator_model().net, settings), std::invalid_argument);
  settings = manipulator_settings();
  settings.derivative_signal = pinnpid::DerivativeSignal::kVelocityError;
  EXPECT_NO_THROW(Manipulator(manipulator_model().net, settings));
  settings.input_box.upper(0) = settings.input_box.lower(0);
  EXPECT_THROW(Manipulator(manipulator_model().net, settings), std::invalid_argument);
  // Barrier: the starting gains must satisfy g > 0 (here g = (0.02 + 0.5)(0 + 1) - 0.52 = 0).
  auto msd = pinnpid_test::msd_settings(msd_model());
  msd.initial_gains.resize(3);
  msd.initial_gains << 0.0, 0.52, 0.02;
  using Constrained = pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>, 20, pinnpid_test::MsdBarrier>;
  EXPECT_THROW(Constrained(msd_model().net, msd), std::invalid_argument);
  // The message of the refusal, or "accepted".
  const auto refusal = [](auto make) {
    try {
      make();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  // The fallback gains: one per gain, in the gain box, and feasible.
  const auto refused = [&refusal](const auto& make, const char* reason) {
    const std::string message = refusal(make);
    EXPECT_NE(message.find(reason), std::string::npos) << message;
  };
  settings = manipulator_settings();
  settings.fallback_gains.setOnes(5);
  refused([&] { Manipulator(manipulator_model().net, settings); }, "fallback_gains must be empty or have one entry per gain");
  settings.fallback_gains.setConstant(6, 4.0);
  refused([&] { Manipulator(manipulator_model().net, settings); }, "fallback_gains must be finite and lie in the gain box");
  settings.fallback_gains.setConstant(6, std::nan(""));
  refused([&] { Manipulator(manipulator_model().net, settings); }, "fallback_gains must be finite and lie in the gain box");
  msd = pinnpid_test::msd_settings(msd_model());
  msd.fallback_gains.resize(3);
  msd.fallback_gains << 0.0, 0.52, 0.02;
  refused([&] { Constrained(msd_model().net, msd); }, "fallback_gains must satisfy the constraint g(F) > 0");
  // A Routh-Hurwitz barrier without the plant's parameters, or on a plant of two inputs, guards
  // nothing: refused by name.
  using Unparametrised = pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>, 20, pinnpid::SecondOrderRouthHurwitz>;
  const auto msd_ok = pinnpid_test::msd_settings(msd_model());
  EXPECT_NE(refusal([&] { Unparametrised(msd_model().net, msd_ok); }).find("finite M > 0, D and K"), std::string::npos);
  EXPECT_NE(refusal([&] { Unparametrised(msd_model().net, msd_ok, {std::nan(""), 0.5, 1.0}); }).find("finite M > 0"),
            std::string::npos);
  EXPECT_EQ(refusal([&] { Unparametrised(msd_model().net, msd_ok, {1.0, 0.5, -0.5}); }), "accepted");  // K < 0: an unstable plant
  using TwoInputs = pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20, pinnpid::SecondOrderRouthHurwitz>;
  EXPECT_NE(refusal([&] { TwoInputs(manipulator_model().net, manipulator_settings(), {1.0, 0.5, 1.0}); })
                .find("three gains [Kp, Ki, Kd]"),
            std::string::npos);
}

TEST(AdaptivePidDeterminism, IterationCapGivesBitIdenticalRuns) {
  for (auto schedule : {pinnpid::GainSchedule::kHeld, pinnpid::GainSchedule::kPerStep}) {
    auto settings = manipulator_settings();
    settings.gain_schedule = schedule;
    Manipulator a(manipulator_model().net, settings);
    Manipulator b(manipulator_model().net, settings);
    Eigen::Vector4d xa(-2.0, 1.5, 0.0, 0.0), xb = xa;
    for (int k = 0; k < 30; ++k) {
      const auto& ra = a.step(xa, Eigen::Vector4d::Zero());
      const auto& rb = b.step(xb, Eigen::Vector4d::Zero());
      ASSERT_EQ(ra.input, rb.input) << "step " << k;
      ASSERT_EQ(ra.gains, rb.gains);
      ASSERT_EQ(ra.cost, rb.cost);
      ASSERT_EQ(ra.compute_us, 0.0);
      xa = a.predicted_state(1);
      xb = b.predicted_state(1);
    }
  }
}

// Simulated time: the model advances it by 5 us per evaluation (so an iteration of the
// 20-step horizon costs 100 us, as does the final forward rollout); reading it is free.
std::int64_t simulated_ns = 0;
long evaluations = 0;
long spike_at = -1;  // this evaluation takes 10 ms more (a preemption)
std::int64_t tick_period_ns = 0;  // > 0: an interrupt of tick_ns lands once in every such period
std::int64_t tick_ns = 0;
std::int64_t read_simulated(void*) noexcept { return simulated_ns; }

struct SlowManipulator {
  using Net = pinnpid_test::ManipulatorNet<double>;
  using Scalar = double;
  static constexpr int kInputSize = 7;
  static constexpr int kOutputSize = 4;
  using Input = Net::Input;
  using Output = Net::Output;
  using Jacobian = Net::Jacobian;
  using Workspace = Net::Workspace;
  const Net* net;
  static void advance() noexcept {
    const std::int64_t before = simulated_ns;
    simulated_ns += ++evaluations == spike_at ? 10'005'000 : 5000;
    if (tick_period_ns > 0 && simulated_ns / tick_period_ns != before / tick_period_ns) simulated_ns += tick_ns;
  }
  void forward(const Input& z, Output& y, Workspace& ws) const noexcept {
    advance();
    net->forward(z, y, ws);
  }
  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J, Workspace& ws) const noexcept {
    advance();
    net->forward_and_jacobian(z, y, J, ws);
  }
};

// A 2 ms budget on the simulated clock, no margin, no measurement-check evaluation (which would
// shift the exact counts the tests expect).
Manipulator::Settings simulated_clock_settings() {
  auto settings = manipulator_settings();
  settings.deterministic = false;
  settings.max_iterations = 1000;
  settings.budget_us = 2000.0;
  settings.budget_margin = 0.0;
  settings.clock = pinnpid::ClockSource{&read_simulated, nullptr};
  settings.innovation_limit = 0.0;
  return settings;
}

TEST(AdaptivePidBudget, InjectedClockStopsBeforeTheBudget) {
  const SlowManipulator model{&manipulator_model().net};
  const auto settings = simulated_clock_settings();
  pinnpid::AdaptivePid<SlowManipulator> controller(model, settings);
  for (int k = 0; k < 3; ++k) {
    const auto& result = controller.step(Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0), Eigen::Vector4d::Zero());
    EXPECT_EQ(result.status, StepStatus::kBudgetExhausted);
    // Iteration i starts at 100 i us (plus 5 us for the e_deri_0 evaluation of the first step)
    // and runs only if it and the final evaluation (100 us each) end by 2000 us: i <= 18, or
    // i <= 17 in the first step.
    EXPECT_EQ(result.iterations, k == 0 ? 18 : 19) << "step " << k;
    EXPECT_LE(result.compute_us, settings.budget_us) << "step " << k;
    EXPECT_GE(result.compute_us, settings.budget_us - 100.0) << "step " << k;
  }
}

// One preempted iteration (10 ms in a 2 ms budget) overruns its own step, but must not stop the
// optimiser in later steps: the interrupt reserve is the second-largest recent excess of a
// duration over its median, so a delay that happens once leaves none, and every later step
// runs its 19 iterations.
TEST(AdaptivePidBudget, OnePreemptedIterationDoesNotStarveLaterSteps) {
  const SlowManipulator model{&manipulator_model().net};
  const auto settings = simulated_clock_settings();
  pinnpid::AdaptivePid<SlowManipulator> controller(model, settings);
  evaluations = 0;
  spike_at = 700;  // inside the second step
  std::vector<int> counts;
  for (int k = 0; k < 20; ++k) {
    counts.push_back(controller.step(Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0), Eigen::Vector4d::Zero()).iterations);
  }
  spike_at = -1;
  std::printf("iterations per step after the preempted one:");
  for (std::size_t k = 1; k < counts.size(); ++k) std::printf(" %d", counts[k]);
  std::printf("\n");
  for (int k = 2; k < 20; ++k) EXPECT_EQ(counts[static_cast<std::size_t>(k)], 19) << "step " << k;
}

// Interrupts that repeat are what the reserve is for: 300 us once per simulated ms, three times
// an iteration of 100 us (as the test machine's 40-120 us timer ticks are against a 9 us MSD
// iteration). Once two have been measured, every step ends inside its 2 ms budget wherever the
// next tick lands, and the reserve costs at most a quarter of the budget.
TEST(AdaptivePidBudget, RepeatedInterruptsAreReservedFor) {
  const SlowManipulator model{&manipulator_model().net};
  auto settings = simulated_clock_settings();
  // The default margin: the reserve is forgotten a little between ticks (1/1024 of the measured
  // time), and the 25 % on the estimates covers that.
  settings.budget_margin = 0.25;
  pinnpid::AdaptivePid<SlowManipulator> controller(model, settings);
  evaluations = 0;
  tick_period_ns = 1'000'000;
  tick_ns = 300'000;
  double worst = 0.0;
  int fewest = settings.max_iterations;
  for (int k = 0; k < 200; ++k) {
    // Steps start at varied phases of the tick, as a control loop's do.
    simulated_ns += 37'000;
    const auto& result = controller.step(Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0), Eigen::Vector4d::Zero());
    if (k < 3) continue;
    worst = std::max(worst, result.compute_us);
    fewest = std::min(fewest, result.iterations);
  }
  tick_period_ns = 0;
  std::printf("300 us interrupt every 1 ms: longest step %.0f us of 2000, fewest iterations %d\n", worst, fewest);
  EXPECT_LE(worst, settings.budget_us);
  // The reserve is capped at a quarter of the budget (500 us): with two ticks (600 us) and the
  // estimate of an iteration and the final evaluation (250 us), iterations start until 650 us.
  EXPECT_GE(fewest, 7);
}

// A stale estimate (the only sample is a 10 ms first iteration, as a cold start or a stall can
// give) refuses every iteration of a 2 ms budget, and only iterations refresh it: each refused
// step shrinks it by 1/8, so an iteration runs again within ~13 steps and the count recovers.
TEST(AdaptivePidBudget, AStaleEstimateIsShrunkUntilAnIterationRefreshesIt) {
  const SlowManipulator model{&manipulator_model().net};
  const auto settings = simulated_clock_settings();
  pinnpid::AdaptivePid<SlowManipulator> controller(model, settings);
  evaluations = 0;
  spike_at = 2;  // in the first iteration (evaluation 1 is the first step's e_deri_0 evaluation)
  std::vector<int> counts;
  for (int k = 0; k < 30; ++k) {
    counts.push_back(controller.step(Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0), Eigen::Vector4d::Zero()).iterations);
  }
  spike_at = -1;
  std::printf("iterations per step after a 10 ms first iteration:");
  for (int c : counts) std::printf(" %d", c);
  std::printf("\n");
  EXPECT_EQ(counts[1], 0);  // the stale estimate refuses
  EXPECT_EQ(counts.back(), 19);
  const auto first_refresh = std::find_if(counts.begin() + 1, counts.end(), [](int c) { return c > 0; });
  EXPECT_LE(first_refresh - counts.begin(), 15);
}

TEST(AdaptivePidAntiWindup, SaturatedInputStopsTheIntegrator) {
  for (bool anti_windup : {true, false}) {
    auto settings = manipulator_settings();
    settings.anti_windup = anti_windup;
    settings.initial_gains.resize(6);
    settings.initial_gains << 3, 3, 3, 3, 0, 0;
    settings.max_iterations = 0;  // keep the initial gains
    Manipulator controller(manipulator_model().net, settings);
    // A large constant error saturates the inputs; the integral keeps pushing the same way.
    const Eigen::Vector4d x(-1.0, 1.0, 0.0, 0.0);
    controller.step(x, Eigen::Vector4d::Zero());
    controller.step(x, Eigen::Vector4d::Zero());
    controller.step(x, Eigen::Vector4d::Zero());
    const double integral = controller.integral_error()(0);
    if (anti_windup) {
      EXPECT_EQ(integral, 0.0);
    } else {
      EXPECT_NEAR(integral, 2 * settings.dt * 1.0, 1e-12);
    }
  }
}

TEST(AdaptivePidConstraint, RouthHurwitzGainsStayStable) {
  auto settings = pinnpid_test::msd_settings(msd_model());
  settings.deterministic = true;
  settings.max_iterations = 200;
  settings.barrier.iterations = 200;
  pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>, 20, pinnpid_test::MsdBarrier> controller(msd_model().net, settings);
  const pinnpid_test::MsdBarrier rh;
  Eigen::Vector2d x(-0.7, 0.0);
  double smallest = 1e9;
  for (int k = 0; k < 60; ++k) {
    const Eigen::Vector2d reference(k < 30 ? 0.3 : -0.5, 0.0);
    const auto& result = controller.step(x, reference);
    ASSERT_TRUE(result.status == StepStatus::kIterationLimit || result.status == StepStatus::kConverged)
        << pinnpid::to_string(result.status);
    const double g = rh.value(result.gains.data(), 3);
    smallest = std::min(smallest, g);
    ASSERT_GT(g, 0.0) << "step " << k;
    x = controller.predicted_state(1);
  }
  std::printf("smallest Routh-Hurwitz margin g(F) over 60 steps: %.3g\n", smallest);
}

TEST(StepStatusNames, EveryStatusHasAName) {
  for (int s = 0; s < pinnpid::kStepStatusCount; ++s) {
    EXPECT_STRNE(pinnpid::to_string(static_cast<StepStatus>(s)), "unknown");
  }
  EXPECT_EQ(pinnpid::most_severe(pinnpid::status_bit(StepStatus::kConverged) |
                                 pinnpid::status_bit(StepStatus::kPredictionOutOfDomain)),
            StepStatus::kPredictionOutOfDomain);
}

}  // namespace
