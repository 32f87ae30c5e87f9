// The PID block around the optimiser: setpoint weights in the applied law, feed-forward,
// externally supplied gains (gain scheduling) and bumpless manual/automatic transfer. The MSD
// PINN is the plant model; the measurement is held where a test needs a known error.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "controller_test_support.hpp"
#include "pinnpid/gain_constraint.hpp"

namespace {

using Net = pinnpid_test::MsdNet<double>;
using Controller = pinnpid::AdaptivePid<Net, 20>;
using State = Controller::State;
using Input = Controller::InputVector;

Controller::Settings frozen_settings(const pinnpid::PinnModel<Net>& model) {
  auto s = pinnpid_test::msd_settings(model);
  s.deterministic = true;
  s.max_iterations = 5;
  s.innovation_limit = 0.0;
  s.initial_gains.resize(3);
  s.initial_gains << 1.2, 1.0, 1.2;  // the paper's fixed PID
  return s;
}

// The applied input at a reference step from 0.04 to 0.09 (the second step) with the state
// held at 0.04, gains frozen: far enough inside the input box that nothing saturates.
double input_at_reference_step(const pinnpid::PinnModel<Net>& model, const Controller::Settings& s) {
  Controller controller(model.net, s);
  controller.freeze_gains(true);
  const State x(0.04, 0.0);
  controller.step(x, State(0.04, 0.0));
  return controller.step(x, State(0.09, 0.0)).input(0);
}

TEST(PidBlock, SetpointWeightsRemoveTheProportionalAndDerivativeKicks) {
  const auto model = pinnpid_test::load_msd<double>();
  const auto s = frozen_settings(model);
  auto no_d_kick = s;
  no_d_kick.derivative_setpoint_weight << 0.0, 1.0;
  auto no_p_kick = s;
  no_p_kick.setpoint_weight << 0.0, 1.0;
  const double plain = input_at_reference_step(model, s);
  const double without_d = input_at_reference_step(model, no_d_kick);
  const double without_p = input_at_reference_step(model, no_p_kick);
  std::printf("input at the step: %.6f (b = c = 1), %.6f (c = 0), %.6f (b = 0)\n", plain, without_d, without_p);
  // c = 0: Kd (= 1.2) x the reference change 0.05 / dT; b = 0: Kp (= 1.2) x the reference 0.09.
  EXPECT_LT(std::fabs(plain), 0.9);
  EXPECT_NEAR(plain - without_d, 1.2 * 0.05 / 0.2, 1e-12);
  EXPECT_NEAR(plain - without_p, 1.2 * 0.09, 1e-12);
}

// The derivative filter in the applied law: on a measured ramp (a constant error slope) with
// only Kd, the input approaches Kd x slope geometrically with ratio a = T_f / (T_f + dT).
TEST(PidBlock, DerivativeFilterIsAFirstOrderLagOnTheErrorDifference) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  s.initial_gains << 0.0, 0.0, 1.0;
  s.derivative_filter_time = 0.6;
  const double a = 0.6 / (0.6 + 0.2), slope = -0.01 / 0.2;  // e = -x, x grows by 0.01 per step
  Controller controller(model.net, s);
  controller.freeze_gains(true);
  std::vector<double> u;
  for (int k = 0; k < 12; ++k) u.push_back(controller.step(State(0.01 * k, 0.0), State(0.0, 0.0)).input(0));
  for (std::size_t k = 2; k < u.size(); ++k) {
    EXPECT_NEAR(u[k] - slope, a * (u[k - 1] - slope), 1e-14) << "step " << k;
  }
  std::printf("filtered derivative input: %.5f %.5f %.5f ... %.5f (slope %.3f, a %.2f)\n", u[1], u[2], u[3], u.back(),
              slope, a);
  s.derivative_filter_time = -1.0;
  EXPECT_THROW(Controller(model.net, s), std::invalid_argument);
}

TEST(PidBlock, FeedforwardAddsToThePidOutputAndRejectsNonFiniteValues) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  s.initial_gains << 0.0, 0.0, 0.0;
  Controller controller(model.net, s);
  controller.freeze_gains(true);
  const State x(0.1, 0.0);
  EXPECT_TRUE(controller.set_feedforward(Input(0.4)));
  EXPECT_DOUBLE_EQ(controller.step(x, State(0.3, 0.0)).input(0), 0.4);
  EXPECT_FALSE(controller.set_feedforward(Input(std::nan(""))));
  EXPECT_DOUBLE_EQ(controller.step(x, State(0.3, 0.0)).input(0), 0.4);  // kept
  EXPECT_TRUE(controller.set_feedforward(Input(3.0)));
  EXPECT_DOUBLE_EQ(controller.step(x, State(0.3, 0.0)).input(0), 1.0);  // clamped to the input box
}

TEST(PidBlock, ExternalGainsBypassOrWarmStartTheOptimiser) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  s.max_iterations = 0;  // the warm start is what the step applies
  Controller controller(model.net, s);
  Controller::GainVector gains(3);
  gains << 2.0, 0.5, 7.0;  // Kd above the box [0, 5]: clipped
  ASSERT_TRUE(controller.set_gains(gains, true));
  const State x(0.1, 0.0), reference(0.3, 0.0);
  const auto& warm = controller.step(x, reference);
  EXPECT_EQ(warm.gains(0), 2.0);
  EXPECT_EQ(warm.gains(1), 0.5);
  EXPECT_EQ(warm.gains(2), 5.0);
  EXPECT_FALSE(controller.gains_frozen());
  gains << 1.0, 1.0, 1.0;
  ASSERT_TRUE(controller.set_gains(gains, false));
  const auto& bypassed = controller.step(x, reference);
  EXPECT_EQ(bypassed.status, pinnpid::StepStatus::kGainsFrozen);
  EXPECT_EQ(bypassed.gains, gains);
  Controller::GainVector wrong(2);
  wrong << 1.0, 1.0;
  EXPECT_FALSE(controller.set_gains(wrong, false));
  gains(0) = std::nan("");
  EXPECT_FALSE(controller.set_gains(gains, false));
  // Gains that violate the Routh-Hurwitz constraint are refused.
  pinnpid::AdaptivePid<Net, 20, pinnpid_test::MsdBarrier> stable(model.net, frozen_settings(model));
  Controller::GainVector unstable(3);
  unstable << 0.0, 5.0, 0.0;  // g = (0 + D)(0 + K) - M 5 < 0
  EXPECT_FALSE(stable.set_gains(unstable, false));
}

TEST(PidBlock, ManualModeAppliesTheOperatorsInputAndReturnsWithoutABump) {
  const auto model = pinnpid_test::load_msd<double>();
  const auto s = frozen_settings(model);
  Controller controller(model.net, s);
  controller.freeze_gains(true);  // the law itself, so that the transfer is exact
  const State x(0.1, 0.0), reference(0.3, 0.0);
  for (int k = 0; k < 5; ++k) controller.step(x, reference);
  const double manual_input = -0.35;
  controller.set_manual(Input(manual_input));
  for (int k = 0; k < 10; ++k) {
    const auto& r = controller.step(x, reference);
    EXPECT_EQ(r.status, pinnpid::StepStatus::kManual);
    EXPECT_EQ(r.input(0), manual_input);
  }
  controller.set_automatic();
  const double back = controller.step(x, reference).input(0);
  // The integral tracked the manual input; back in automatic it grows by one interval's
  // increment of the (constant) error: a bump of at most Ki dT |e|.
  const double bound = 1.0 * 0.2 * 0.2;
  std::printf("manual %.6f, first automatic step %.6f (bound on the bump %.3g)\n", manual_input, back, bound);
  EXPECT_LE(std::fabs(back - manual_input), bound + 1e-12);
  // A non-finite manual input holds the last applied one; one outside the box is clamped.
  controller.set_manual(Input(std::nan("")));
  EXPECT_EQ(controller.step(x, reference).input(0), back);
  controller.set_manual(Input(-4.0));
  EXPECT_EQ(controller.step(x, reference).input(0), -1.0);
}

// Angle wrap-around on the manipulator's joint angles: a reference just below pi seen from a
// state just above -pi is 0.1 rad the short way round, not 2 pi - 0.1.
TEST(PidBlock, AngleWrapAroundTurnsTheShortWayRound) {
  const auto model = pinnpid_test::load_manipulator<double>();
  auto s = pinnpid_test::manipulator_settings(model);
  s.deterministic = true;
  s.innovation_limit = 0.0;
  s.initial_gains.resize(6);
  s.initial_gains << 1.0, 1.0, 0.0, 0.0, 0.0, 0.0;  // Kp only
  const double pi = 3.14159265358979323846;
  const Eigen::Vector4d x(-pi + 0.05, 0.0, 0.0, 0.0), reference(pi - 0.05, 0.0, 0.0, 0.0);
  pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> plain(model.net, s);
  s.angle_wraparound << true, true, false, false;
  pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> wrapping(model.net, s);
  plain.freeze_gains(true);
  wrapping.freeze_gains(true);
  EXPECT_EQ(plain.step(x, reference).input(0), 0.48);  // 2 pi - 0.1 the long way: saturated
  EXPECT_NEAR(wrapping.step(x, reference).input(0), -0.1, 1e-12);
}


// `s` with the general 1 x 6 gain matrix (box [0, 1], no initial gains).
Controller::Settings with_full_matrix(Controller::Settings s) {
  s.gain_structure = pinnpid::GainStructure::kFullMatrix;
  s.gain_lower.setZero(6);
  s.gain_upper.setConstant(6, 1.0);
  s.initial_gains.resize(0);
  return s;
}

// The settings error of `s` (empty when it is accepted).
std::string settings_error(const pinnpid::PinnModel<Net>& model, const Controller::Settings& s) {
  try {
    Controller controller(model.net, s);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

// Back-calculation in the applied law: with the state held far below the reference the input
// saturates at u_max = 1; the integral then follows e_int += dT e + dT / (T_t Ki) (u_max - v)
// with v = Kp e + Ki e_int (Kd = 0), and settles where v = u_max + T_t Ki e, the classical
// back-calculation equilibrium, instead of stopping (conditional integration) or winding up.
TEST(PidBlock, BackCalculationTracksTheSaturatedInput) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  s.initial_gains << 1.2, 1.0, 0.0;
  s.anti_windup_strategy = pinnpid::AntiWindupStrategy::kBackCalculation;
  s.tracking_time_constant = 0.5;
  const double kp = 1.2, ki = 1.0, dt = 0.2, tt = 0.5, e = 0.9;
  Controller controller(model.net, s);
  controller.freeze_gains(true);
  const State x(0.0, 0.0), reference(e, 0.0);
  double integral = 0.0;
  for (int k = 0; k < 60; ++k) {
    const auto& r = controller.step(x, reference);
    EXPECT_EQ(r.input(0), 1.0) << "step " << k;
    EXPECT_NEAR(controller.integral_error()(0), integral, 1e-12) << "step " << k;
    const double v = kp * e + ki * integral;
    integral += dt * e + dt / (tt * ki) * (1.0 - v);
  }
  const double settled = (1.0 + tt * ki * e - kp * e) / ki;
  std::printf("back-calculation: integral %.12f, equilibrium %.12f (conditional integration: 0)\n",
              controller.integral_error()(0), settled);
  EXPECT_NEAR(controller.integral_error()(0), settled, 1e-9);
  // Refused where it cannot apply, and T_t must be positive.
  auto full = with_full_matrix(s);
  EXPECT_NE(settings_error(model, full).find("kBackCalculation needs kPerCoordinate"), std::string::npos);
  full.anti_windup = false;  // off: nothing to refuse
  EXPECT_EQ(settings_error(model, full), "");
  auto zero = s;
  zero.tracking_time_constant = 0.0;
  EXPECT_NE(settings_error(model, zero).find("tracking_time_constant must be positive"), std::string::npos);
}

// The output rate limit in the applied law: every change of the applied input, from the
// initial input on, through a reference step, manual mode and back, is at most r.
TEST(PidBlock, OutputRateLimitBoundsEveryChangeOfTheAppliedInput) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  const double r = 0.15;
  s.input_rate_limit << r;
  s.initial_input << -0.2;
  Controller controller(model.net, s);
  auto unlimited_settings = s;
  unlimited_settings.input_rate_limit << std::numeric_limits<double>::infinity();
  Controller unlimited(model.net, unlimited_settings);
  controller.freeze_gains(true);
  unlimited.freeze_gains(true);
  const State x(0.0, 0.0);
  double previous = -0.2, largest = 0.0, largest_unlimited = 0.0, previous_unlimited = -0.2;
  std::vector<double> u;
  for (int k = 0; k < 40; ++k) {
    const State reference(k < 10 ? 0.9 : (k < 20 ? -0.9 : 0.0), 0.0);
    if (k == 25) controller.set_manual(Input(-1.0));
    if (k == 32) controller.set_automatic();
    const double now = controller.step(x, reference).input(0);
    const double free = unlimited.step(x, reference).input(0);
    if (k == 0) {
      EXPECT_DOUBLE_EQ(now, -0.2 + r);  // measured from the initial input
    }
    EXPECT_LE(std::fabs(now), 1.0);
    largest = std::max(largest, std::fabs(now - previous));
    largest_unlimited = std::max(largest_unlimited, std::fabs(free - previous_unlimited));
    previous = now;
    previous_unlimited = free;
    u.push_back(now);
  }
  std::printf("rate limit %.2f: largest change %.6f (unlimited %.6f); u_0..u_3 %.3f %.3f %.3f %.3f\n", r, largest,
              largest_unlimited, u[0], u[1], u[2], u[3]);
  EXPECT_LE(largest, r + 1e-15);
  EXPECT_GT(largest_unlimited, 1.0);
  EXPECT_DOUBLE_EQ(u[26], std::max(u[25] - r, -1.0));  // manual mode (-1) is limited too
  EXPECT_LT(u[25], u[24]);
  s.input_rate_limit << 0.0;
  EXPECT_NE(settings_error(model, s).find("input_rate_limit must be positive"), std::string::npos);
}

// The error deadband in the applied law: an error inside the band gives no P, I or D action
// (the input stays 0 with Kp, Ki, Kd = 1.2, 1.0, 1.2, exactly from the second step on);
// outside it the law is the plain one (bit-identical).
TEST(PidBlock, ErrorDeadbandZeroesSmallErrorsInThePidTerms) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  s.error_deadband << 0.05, 0.0;
  auto plain_settings = s;
  plain_settings.error_deadband.setZero();
  for (const double target : {0.13, 0.25}) {  // errors 0.03 (inside) and 0.15 (outside)
    s.reference_init << target, 0.0;  // no derivative kick on the first step
    plain_settings.reference_init = s.reference_init;
    Controller banded(model.net, s);
    Controller plain(model.net, plain_settings);
    banded.freeze_gains(true);
    plain.freeze_gains(true);
    const State x(0.1, 0.0), reference(target, 0.0);
    for (int k = 0; k < 8; ++k) {
      const double with = banded.step(x, reference).input(0);
      const double without = plain.step(x, reference).input(0);
      // The first step's e_deri_0 is not an error difference but the model's -d/dt phi(0) (here
      // 3e-4, not deadbanded): from the second step on the law has only deadbanded errors.
      if (target < 0.15 && k == 0) {
        EXPECT_LT(std::fabs(with), 1e-3);
      } else if (target < 0.15) {
        EXPECT_EQ(with, 0.0) << "step " << k;
        EXPECT_GT(without, 0.03) << "step " << k;
      } else {
        EXPECT_EQ(with, without) << "step " << k;
      }
    }
  }
  s.error_deadband << -0.1, 0.0;
  EXPECT_NE(settings_error(model, s).find("error_deadband must be finite and non-negative"), std::string::npos);
}

// The error integral's box (ros2's i_clamp_min / i_clamp_max), with sides of different size:
// the state held at 0, an error of +0.2 drives e_int up to its upper limit 0.1 and one of -0.2
// down to its lower limit -0.3, where the input is the PID law on the clamped integral; the
// same controller without the box winds past it.
TEST(PidBlock, IntegralBoxClampsEachSideOfTheErrorIntegral) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  s.initial_gains << 1.2, 1.0, 0.0;
  auto free_settings = s;
  s.integral_lower << -0.3, -1.0;
  s.integral_upper << 0.1, 1.0;
  const double kp = 1.2, ki = 1.0, e = 0.2;
  Controller controller(model.net, s);
  Controller unclamped(model.net, free_settings);
  controller.freeze_gains(true);
  unclamped.freeze_gains(true);
  const State x(0.0, 0.0);
  for (const double error : {e, -e}) {
    for (int k = 0; k < 20; ++k) {
      const double input = controller.step(x, State(error, 0.0)).input(0);
      unclamped.step(x, State(error, 0.0));
      EXPECT_NEAR(input, kp * error + ki * controller.integral_error()(0), 1e-12) << "step " << k;
      EXPECT_GE(controller.integral_error()(0), -0.3);
      EXPECT_LE(controller.integral_error()(0), 0.1);
    }
    EXPECT_EQ(controller.integral_error()(0), error > 0.0 ? 0.1 : -0.3);
    if (error > 0.0) {
      EXPECT_GT(unclamped.integral_error()(0), 0.5);  // 19 x dT x 0.2 without the box
    }
  }
  for (const double lower : {0.1, std::numeric_limits<double>::quiet_NaN()}) {
    auto bad = s;
    bad.integral_lower(0) = lower;
    EXPECT_NE(settings_error(model, bad).find("integral_lower must be <= 0 and integral_upper >= 0"), std::string::npos);
  }
  auto bad = s;
  bad.integral_upper(1) = -0.5;
  EXPECT_NE(settings_error(model, bad).find("integral_lower must be <= 0 and integral_upper >= 0"), std::string::npos);
}

// IntegralForm::kGainWeighted: the integral term I integrates Ki e. With the gains frozen it is
// Ki e_int of the paper's form (the same inputs to rounding); a new Ki leaves I as it is, where
// the paper's form rescales all that was integrated; the manual transfer sets I itself, so it
// is bumpless also where Ki = 0. The error is held constant (state and reference held) so that
// every step's increment is dT e.
TEST(PidBlock, GainWeightedIntegralKeepsItsTermAcrossAGainChange) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = frozen_settings(model);
  auto weighted_settings = s;
  weighted_settings.integral_form = pinnpid::IntegralForm::kGainWeighted;
  const double kp = 1.2, ki = 1.0, kd = 1.2, dt = 0.2, e = 0.2;
  Controller paper(model.net, s);
  Controller weighted(model.net, weighted_settings);
  paper.freeze_gains(true);
  weighted.freeze_gains(true);
  const State x(0.1, 0.0), reference(0.1 + e, 0.0);
  double last = 0.0;
  for (int k = 0; k < 6; ++k) {
    const double u_paper = paper.step(x, reference).input(0);
    last = weighted.step(x, reference).input(0);
    EXPECT_NEAR(last, u_paper, 1e-12) << "step " << k;
    EXPECT_NEAR(weighted.integral_error()(0), ki * paper.integral_error()(0), 1e-12) << "step " << k;
  }
  const double integrated = paper.integral_error()(0);  // whole intervals of dT e
  EXPECT_GT(integrated, 3 * dt * e);
  Controller::GainVector gains(3);
  gains << kp, 0.25, kd;
  ASSERT_TRUE(paper.set_gains(gains, false));
  ASSERT_TRUE(weighted.set_gains(gains, false));
  const double u_paper = paper.step(x, reference).input(0);
  const double u_weighted = weighted.step(x, reference).input(0);
  // The paper's form: the new Ki on all of e_int. Gain-weighted: I (= Ki e_int, integrated with
  // the old Ki) plus one interval's increment at the new one (set_gains replaces the last
  // step's gains, which weight the increment since it).
  std::printf("Ki 1 -> 0.25: paper's form %.6f -> %.6f, gain-weighted %.6f -> %.6f\n", last, u_paper, last, u_weighted);
  EXPECT_NEAR(u_paper, kp * e + 0.25 * (integrated + dt * e), 1e-12);
  EXPECT_NEAR(u_weighted, kp * e + ki * integrated + 0.25 * dt * e, 1e-12);
  EXPECT_NEAR(weighted.step(x, reference).input(0), kp * e + ki * integrated + 2 * 0.25 * dt * e, 1e-12);
  // Bumpless back from manual mode with Ki = 0: I takes the manual input (the paper's form
  // cannot: Ki e_int stays 0 whatever e_int is).
  gains << kp, 0.0, kd;
  ASSERT_TRUE(paper.set_gains(gains, false));
  ASSERT_TRUE(weighted.set_gains(gains, false));
  for (Controller* c : {&paper, &weighted}) {
    c->step(x, reference);
    c->set_manual(Input(-0.35));
    c->step(x, reference);
    c->set_automatic();
  }
  EXPECT_NEAR(weighted.step(x, reference).input(0), -0.35, 1e-12);
  EXPECT_NEAR(paper.step(x, reference).input(0), kp * e, 1e-12);  // the bump of the paper's form
  // Refused where it cannot apply.
  const std::string full = settings_error(model, with_full_matrix(weighted_settings));
  EXPECT_NE(full.find("integral_form kGainWeighted needs kPerCoordinate"), std::string::npos);
  auto boxed = weighted_settings;
  boxed.integral_upper(0) = 1.0;
  EXPECT_NE(settings_error(model, boxed).find("integral_form kGainWeighted takes no integral box"), std::string::npos);
  auto unknown = s;
  unknown.integral_form = static_cast<pinnpid::IntegralForm>(7);
  EXPECT_NE(settings_error(model, unknown).find("integral_form must be one of"), std::string::npos);
}

}  // namespace
