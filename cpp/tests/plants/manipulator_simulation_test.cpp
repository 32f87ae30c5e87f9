// CVODE on the manipulator: energy conservation without friction, the stick/slip hybrid
// (scenarios, and agreement with the eps -> 0 limit of a tanh(dbeta/eps) regularisation), and a
// settled 60 s closed loop that must finish quickly.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <vector>

#include "pinnpid/plants/two_link_manipulator.hpp"
#include "pinnpid/sim/ode_model.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"
#include "support/regularized_coulomb_manipulator.hpp"

namespace {

using pinnpid::OdeModel;
using pinnpid::SimulatorSettings;
using pinnpid::TwoLinkManipulatorParams;
using pinnpid::ZohSimulator;
using pinnpid::test_support::RegularizedCoulombManipulator;
using Manipulator = pinnpid::TwoLinkManipulator<double>;

TEST(ManipulatorSimulation, FrictionlessUnforcedMotionConservesEnergy) {
  const Manipulator plant(TwoLinkManipulatorParams::without_friction());
  ZohSimulator simulator(plant);
  const Eigen::VectorXd u = Eigen::VectorXd::Zero(2);
  const std::vector<Eigen::Vector4d> starts = {
      {2.5, -1.0, 0.5, -0.8},         // large swing through the upright region
      {M_PI - 0.3, 0.4, 1.0, 0.0},    // near the hanging position, moving
      {0.3, 0.2, 0.0, 0.0},           // falls from near upright: large velocities
      {-1.2, 2.0, -2.0, 2.5}};
  for (const Eigen::Vector4d& start : starts) {
    const double e0 = plant.energy(start);
    ASSERT_GT(std::abs(e0), 1.0);
    Eigen::VectorXd x = start;
    double worst = 0.0;
    long steps = 0;
    for (int k = 0; k < 50; ++k) {  // 50 ZOH intervals of 0.2 s = 10 s
      x = simulator.advance(x, u, 0.2);
      steps += simulator.last_stats().steps;
      EXPECT_EQ(simulator.last_stats().mode_switches, 0);
      worst = std::max(worst, std::abs(plant.energy(x) - e0) / std::abs(e0));
    }
    std::printf("energy drift over 10 s from [%g, %g, %g, %g] (E0 = %.4f): max relative %.2e, "
                "%ld steps\n",
                start(0), start(1), start(2), start(3), e0, worst, steps);
    EXPECT_LE(worst, 1e-7);
  }
}

// Runs one interval with the hybrid model and with the regularisation, returns the max state
// difference over `times`.
double hybrid_vs_regularized(ZohSimulator& hybrid, ZohSimulator& regularized,
                             const Eigen::VectorXd& x0, const Eigen::VectorXd& u,
                             const std::vector<double>& times) {
  const Eigen::MatrixXd a = hybrid.simulate(x0, u, times);
  const Eigen::MatrixXd b = regularized.simulate(x0, u, times);
  return (a - b).cwiseAbs().maxCoeff();
}

std::vector<double> uniform_times(double end, int count) {
  std::vector<double> times(static_cast<std::size_t>(count));
  for (int i = 0; i < count; ++i) times[static_cast<std::size_t>(i)] = end * (i + 1) / count;
  return times;
}

constexpr double kRegularizationEps = 1e-7;
// The regularised solution differs from the Filippov one by O(eps) in velocity while sticking
// (dbeta ~ eps atanh(lambda / c)) and by the smoothing of each crossing.
constexpr double kRegularizationTolerance = 1e-5;

TEST(ManipulatorSimulation, JointStaysStuckWhileFrictionHoldsIt) {
  ZohSimulator simulator{Manipulator()};
  // Hanging at rest with a joint-2 torque 161 * 0.002 = 0.32 < 0.492: joint 2 does not move.
  const Eigen::VectorXd x0 = Eigen::Vector4d(M_PI, 0.0, 0.0, 0.0);
  const Eigen::VectorXd u = Eigen::Vector2d(0.0, 0.002);
  const Eigen::MatrixXd states = simulator.simulate(x0, u, uniform_times(2.0, 20));
  EXPECT_EQ(simulator.last_stats().initial_mode, Manipulator::kStick);
  EXPECT_EQ(simulator.last_stats().mode_switches, 0);
  for (Eigen::Index i = 0; i < states.rows(); ++i) {
    EXPECT_EQ(states(i, 1), 0.0);
    EXPECT_EQ(states(i, 3), 0.0);
  }
  // A torque above the friction limit (161 * 0.004 = 0.64) moves it at once, slowly: the
  // excess 0.15 against the steep 8.342 tanh(100 dbeta) friction allows ~1.7e-4 rad/s.
  const Eigen::VectorXd strong = Eigen::Vector2d(0.0, 0.004);
  const Eigen::VectorXd moved = simulator.advance(x0, strong, 0.2);
  EXPECT_EQ(simulator.last_stats().initial_mode, Manipulator::kSlipPositive);
  EXPECT_EQ(simulator.last_stats().mode_switches, 0);
  EXPECT_GT(moved(1), 1e-5);
  EXPECT_GT(moved(3), 1e-4);
}

TEST(ManipulatorSimulation, SlidingJointComesToRestAndSticks) {
  ZohSimulator simulator{Manipulator()};
  ZohSimulator regularized(std::make_shared<RegularizedCoulombManipulator>(kRegularizationEps));
  const Eigen::VectorXd x0 = Eigen::Vector4d(M_PI, 0.0, 0.0, 0.05);
  const Eigen::VectorXd u = Eigen::Vector2d::Zero();
  const std::vector<double> times = uniform_times(0.2, 40);
  const Eigen::MatrixXd states = simulator.simulate(x0, u, times);
  const auto stats = simulator.last_stats();
  EXPECT_EQ(stats.initial_mode, Manipulator::kSlipPositive);
  EXPECT_EQ(stats.mode_switches, 1);
  EXPECT_EQ(stats.final_mode, Manipulator::kStick);
  EXPECT_EQ(states(states.rows() - 1, 3), 0.0);
  EXPECT_GT(states(states.rows() - 1, 1), 0.0);
  const double difference = hybrid_vs_regularized(simulator, regularized, x0, u, times);
  std::printf("slide -> stick: hybrid vs tanh(db/%.0e) regularisation: max difference %.2e\n",
              kRegularizationEps, difference);
  EXPECT_LE(difference, kRegularizationTolerance);
}

TEST(ManipulatorSimulation, VelocityReversalSwitchesSlipDirection) {
  ZohSimulator simulator{Manipulator()};
  ZohSimulator regularized(std::make_shared<RegularizedCoulombManipulator>(kRegularizationEps));
  const Eigen::VectorXd x0 = Eigen::Vector4d(0.5, 0.0, 0.0, 0.3);
  const Eigen::VectorXd u = Eigen::Vector2d(0.0, -0.3);
  const std::vector<double> times = uniform_times(0.2, 40);
  const Eigen::MatrixXd states = simulator.simulate(x0, u, times);
  const auto stats = simulator.last_stats();
  EXPECT_EQ(stats.initial_mode, Manipulator::kSlipPositive);
  EXPECT_EQ(stats.mode_switches, 1);
  EXPECT_EQ(stats.final_mode, Manipulator::kSlipNegative);
  EXPECT_LT(states(states.rows() - 1, 3), 0.0);
  const double difference = hybrid_vs_regularized(simulator, regularized, x0, u, times);
  std::printf("reversal: hybrid vs regularisation: max difference %.2e\n", difference);
  EXPECT_LE(difference, kRegularizationTolerance);
}

// An input that puts the stick friction torque lambda within rounding of the Coulomb level c:
// each one-sided vector field then points along dbeta = 0 to within rounding, and a switching
// rule without a margin went round stick -> slip -> stick (or slip -> slip) without t moving
// until max_mode_switches_per_interval (a timed closed loop under load met it at t = 3e-17 s
// into an interval, from [-1.07e-3, -1.43e-3, 2.0e-4, -1.4e-26]). Every input from 20 ulps
// below to 20 above the breakaway one, from that state and from rest at the upright
// equilibrium, must integrate the interval, with few switches.
TEST(ManipulatorSimulation, InputAtTheBreakawayLevelIntegratesWithoutChattering) {
  const Manipulator plant;
  ZohSimulator simulator{plant};
  const std::vector<Eigen::Vector4d> starts = {
      {-0.0010701698413623311, -0.0014265349315842198, 0.00019999032455398461, -1.3782977736021518e-26},
      {0.0, 0.0, 0.0, 0.0}};
  for (const Eigen::Vector4d& start : starts) {
    // lambda is affine and increasing in u2: bisect for the smallest u2 with lambda >= c.
    const auto lambda = [&](double u2) {
      return plant.stick_friction_torque(start, Eigen::Vector2d(0.0, u2));
    };
    double lo = -0.5, hi = 0.5;
    ASSERT_LT(lambda(lo), plant.coulomb_friction());
    ASSERT_GT(lambda(hi), plant.coulomb_friction());
    while (std::nextafter(lo, hi) < hi) {
      const double mid = 0.5 * (lo + hi);
      (lambda(mid) >= plant.coulomb_friction() ? hi : lo) = mid;
    }
    double u2 = hi;
    for (int k = 0; k < 20; ++k) u2 = std::nextafter(u2, -1.0);
    for (int k = 0; k <= 40; ++k, u2 = std::nextafter(u2, 1.0)) {
      const Eigen::VectorXd x0 = start;
      EXPECT_NO_THROW(simulator.advance(x0, Eigen::Vector2d(0.0, u2), 0.1))
          << "u2 = " << u2 << " (" << k - 20 << " ulps from breakaway), start " << start.transpose();
      EXPECT_LE(simulator.last_stats().mode_switches, 4) << "u2 = " << u2;
    }
  }
}

TEST(ManipulatorSimulation, StuckJointBreaksAwayWhenTheLinkMoves) {
  ZohSimulator simulator{Manipulator()};
  ZohSimulator regularized(std::make_shared<RegularizedCoulombManipulator>(kRegularizationEps));
  // Hanging at rest, a small joint-1 torque 161 u1: joint 2 starts stuck (the coupling needs
  // lambda = -(M21 / M11) 161 u1 = -0.43 > -0.492), but as link 1 swings out to its new
  // equilibrium, gravity on link 2 raises the holding torque to -82.6 u1 = -0.66: it breaks
  // away in the negative direction during the swing.
  const Eigen::VectorXd x0 = Eigen::Vector4d(M_PI, 0.0, 0.0, 0.0);
  const Eigen::VectorXd u = Eigen::Vector2d(0.008, 0.0);
  const std::vector<double> times = uniform_times(20.0, 200);
  const Eigen::MatrixXd states = simulator.simulate(x0, u, times);
  const auto stats = simulator.last_stats();
  std::printf("creep: initial mode %s, %ld switches, final mode %s, %ld steps\n",
              Manipulator::mode_name(stats.initial_mode), stats.mode_switches,
              Manipulator::mode_name(stats.final_mode), stats.steps);
  EXPECT_EQ(stats.initial_mode, Manipulator::kStick);
  EXPECT_GE(stats.mode_switches, 1);
  EXPECT_LT(states.col(1).minCoeff(), -1e-4);
  const double difference = hybrid_vs_regularized(simulator, regularized, x0, u, times);
  std::printf("creep: hybrid vs regularisation: max difference %.2e\n", difference);
  EXPECT_LE(difference, kRegularizationTolerance);
}

// The paper's fixed PID (REFERENCE.md section 3) on the angle errors, derivative on the
// velocity error, integral of the error over each interval as in the paper's e_int update.
struct ClosedLoopRun {
  std::vector<double> times;
  std::vector<Eigen::Vector4d> states;
  std::vector<Eigen::Vector2d> inputs;  // one per interval
  long steps = 0, switches = 0, max_switches_per_interval = 0, stick_intervals = 0;
  double seconds = 0.0;
};

ClosedLoopRun run_fixed_pid(ZohSimulator& simulator, const Eigen::Vector4d& x0, int intervals) {
  const double dt = 0.2, kp = 2.0, ki = 0.3, kd = 0.2, bound = 0.48;
  const int samples = 20;
  const std::vector<double> times = uniform_times(dt, samples);
  ClosedLoopRun run;
  Eigen::VectorXd x = x0;
  Eigen::Vector2d integral = Eigen::Vector2d::Zero();
  run.times.push_back(0.0);
  run.states.push_back(x0);
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < intervals; ++k) {
    const Eigen::Vector2d error = -x.head<2>();
    const Eigen::Vector2d velocity_error = -x.tail<2>();
    const Eigen::VectorXd u =
        (kp * error + ki * integral + kd * velocity_error).cwiseMax(-bound).cwiseMin(bound);
    const Eigen::MatrixXd states = simulator.simulate(x, u, times);
    const auto& stats = simulator.last_stats();
    run.steps += stats.steps;
    run.switches += stats.mode_switches;
    run.max_switches_per_interval = std::max(run.max_switches_per_interval, stats.mode_switches);
    run.stick_intervals += stats.final_mode == Manipulator::kStick ? 1 : 0;
    // Trapezoidal integral of the angle error over the interval.
    Eigen::Vector2d previous = error;
    for (int i = 0; i < samples; ++i) {
      const Eigen::Vector2d current = -states.row(i).head<2>().transpose();
      integral += 0.5 * (dt / samples) * (previous + current);
      previous = current;
      run.times.push_back(k * dt + times[static_cast<std::size_t>(i)]);
      run.states.push_back(states.row(i).transpose());
    }
    run.inputs.push_back(u);
    x = states.bottomRows<1>().transpose();
  }
  run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return run;
}

// 2 % settling time of joint j: from then on |angle| stays within 2 % of the initial error.
double settling_time(const ClosedLoopRun& run, int joint) {
  const double band = 0.02 * std::abs(run.states.front()(joint));
  double settled_at = 0.0;
  for (std::size_t i = 0; i < run.states.size(); ++i) {
    if (std::abs(run.states[i](joint)) > band) {
      settled_at = i + 1 < run.times.size() ? run.times[i + 1]
                                            : std::numeric_limits<double>::infinity();
    }
  }
  return settled_at;
}

TEST(ManipulatorSimulation, SettledFixedPidLoopFinishesQuickly) {
  ZohSimulator simulator{Manipulator()};
  const ClosedLoopRun run = run_fixed_pid(simulator, Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0), 300);
  const double settle_alpha = settling_time(run, 0);
  const double settle_beta = settling_time(run, 1);
  const Eigen::Vector4d final_state = run.states.back();
  std::printf("fixed PID, 60 s (300 ZOH intervals) at rtol 1e-10: %.3f s wall (%.0f us per "
              "interval), %ld steps (%.0f per interval), %ld mode switches (max %ld in one "
              "interval), %ld intervals end stuck; 2%% settling: alpha %.2f s, beta %.2f s; "
              "final state [%.2e, %.2e, %.2e, %.2e]\n",
              run.seconds, 1e6 * run.seconds / 300, run.steps, run.steps / 300.0, run.switches,
              run.max_switches_per_interval, run.stick_intervals, settle_alpha, settle_beta,
              final_state(0), final_state(1), final_state(2), final_state(3));
  EXPECT_LT(run.seconds, 10.0);
  EXPECT_LT(run.steps, 300L * 2000);
  EXPECT_LT(run.max_switches_per_interval, 100);
  EXPECT_LT(settle_alpha, 60.0);
  EXPECT_LT(settle_beta, 60.0);
}

// Every interval of the closed loop, restarted from the hybrid state, against the
// regularisation: the hybrid logic is right where it matters (settling, sticking, hunting).
TEST(ManipulatorSimulation, ClosedLoopIntervalsAgreeWithRegularisedFriction) {
  ZohSimulator simulator{Manipulator()};
  ZohSimulator regularized(std::make_shared<RegularizedCoulombManipulator>(kRegularizationEps));
  const ClosedLoopRun run = run_fixed_pid(simulator, Eigen::Vector4d(-2.0, 1.5, 0.0, 0.0), 300);
  const std::vector<double> times = uniform_times(0.2, 10);
  double worst = 0.0;
  long regularized_steps = 0;
  for (std::size_t k = 0; k < run.inputs.size(); ++k) {
    const Eigen::VectorXd x0 = run.states[k * 20];
    const Eigen::VectorXd u = run.inputs[k];
    worst = std::max(worst, hybrid_vs_regularized(simulator, regularized, x0, u, times));
    regularized_steps += regularized.last_stats().steps;
  }
  std::printf("closed loop, 300 intervals: hybrid vs tanh(db/%.0e): max difference %.2e "
              "(regularised model: %ld steps)\n",
              kRegularizationEps, worst, regularized_steps);
  EXPECT_LE(worst, kRegularizationTolerance);
}

}  // namespace
