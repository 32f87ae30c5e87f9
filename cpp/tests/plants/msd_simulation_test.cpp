// CVODE on the mass-spring-damper against the exact ZOH solution: for xdot = A x + B u with u
// held, [x(t); u] = expm([A B; 0 0] t) [x0; u].
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <unsupported/Eigen/MatrixFunctions>

#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include "pinnpid/plants/mass_spring_damper.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"

namespace {

using pinnpid::MassSpringDamper;
using pinnpid::MassSpringDamperParams;
using pinnpid::ZohSimulator;

Eigen::Matrix3d augmented_system(const MassSpringDamperParams& p) {
  Eigen::Matrix3d augmented = Eigen::Matrix3d::Zero();
  augmented(0, 1) = 1.0;
  augmented(1, 0) = -p.stiffness / p.mass;
  augmented(1, 1) = -p.damping / p.mass;
  augmented(1, 2) = 1.0 / p.mass;
  return augmented;
}

Eigen::Vector2d exact_zoh(const Eigen::Matrix3d& augmented, const Eigen::Vector2d& x0, double u,
                          double t) {
  const Eigen::Matrix3d transition = (augmented * t).exp();
  return (transition * Eigen::Vector3d(x0(0), x0(1), u)).head<2>();
}

// 200 consecutive 0.2 s intervals with random inputs in the box. Chained: CVODE continues from
// its own previous state (the bound then covers accumulated error too); otherwise every
// interval restarts from the exact state.
enum class Restart { kFromOwnState, kFromExactState };

struct ChainResult {
  double max_error = 0.0;      // max |CVODE - exact| over all states and output times
  double max_abs_state = 0.0;  // max |exact state| over the same samples
  double seconds_per_interval = 0.0;
};

ChainResult compare_chain(const MassSpringDamperParams& params, unsigned seed, Restart restart) {
  const MassSpringDamper<> plant(params);
  ZohSimulator simulator(plant);
  const Eigen::Matrix3d augmented = augmented_system(params);
  std::mt19937_64 rng(seed);
  const auto box = MassSpringDamper<>::state_box();
  Eigen::Vector2d x_exact(std::uniform_real_distribution<double>(box.lower(0), box.upper(0))(rng),
                          std::uniform_real_distribution<double>(box.lower(1), box.upper(1))(rng));
  Eigen::VectorXd x_cvode = x_exact;
  std::uniform_real_distribution<double> input(-1.0, 1.0);
  const std::vector<double> times = {0.0, 0.05, 0.1, 0.13, 0.2};
  ChainResult result;
  double simulate_seconds = 0.0;
  for (int k = 0; k < 200; ++k) {
    const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, input(rng));
    const auto start = std::chrono::steady_clock::now();
    const Eigen::MatrixXd states = simulator.simulate(x_cvode, u, times);
    simulate_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
                            .count();
    for (std::size_t i = 0; i < times.size(); ++i) {
      const Eigen::Vector2d expected = exact_zoh(augmented, x_exact, u(0), times[i]);
      result.max_error =
          std::max(result.max_error, (states.row(static_cast<Eigen::Index>(i)).transpose() - expected)
                                         .cwiseAbs()
                                         .maxCoeff());
      result.max_abs_state = std::max(result.max_abs_state, expected.cwiseAbs().maxCoeff());
    }
    x_exact = exact_zoh(augmented, x_exact, u(0), 0.2);
    x_cvode = restart == Restart::kFromOwnState ? Eigen::VectorXd(states.bottomRows<1>().transpose())
                                                : Eigen::VectorXd(x_exact);
  }
  result.seconds_per_interval = simulate_seconds / 200;
  return result;
}

TEST(MsdSimulation, MatchesExactZohSolutionOver200Intervals) {
  const ChainResult chain = compare_chain(MassSpringDamperParams{}, 42, Restart::kFromOwnState);
  std::printf("MSD (M=1, D=0.5, K=1): max |CVODE - expm| over 200 chained 0.2 s intervals = %.3e "
              "(max |x| %.2f); %.1f us per interval (5 output times, rtol 1e-10, atol 1e-12)\n",
              chain.max_error, chain.max_abs_state, 1e6 * chain.seconds_per_interval);
  EXPECT_LE(chain.max_error, 1e-8);
}

TEST(MsdSimulation, MatchesExactZohSolutionForOtherParameters) {
  // Lightly damped (zeta = 0.008) and faster (omega = 6.3 rad/s, velocities up to ~13): 40 s
  // are 40 barely damped periods, over which a chained run accumulates each interval's error,
  // so the chain is only reported. Each interval from the exact state must be accurate to 1e-8
  // relative to the state's magnitude (the tolerance is relative, rtol = 1e-10).
  const MassSpringDamperParams params{0.5, 0.05, 20.0};
  const ChainResult per_interval = compare_chain(params, 7, Restart::kFromExactState);
  const ChainResult chained = compare_chain(params, 7, Restart::kFromOwnState);
  std::printf("MSD (M=0.5, D=0.05, K=20): max error per interval %.3e (max |x| %.2f), chained "
              "over 200 intervals %.3e\n",
              per_interval.max_error, per_interval.max_abs_state, chained.max_error);
  EXPECT_LE(per_interval.max_error, 1e-8 * per_interval.max_abs_state);
}

TEST(MsdSimulation, ZeroAndRepeatedTimesAndAdvance) {
  const MassSpringDamper<> plant;
  ZohSimulator simulator(plant);
  const Eigen::VectorXd x0 = Eigen::Vector2d(0.3, -0.4);
  const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, 0.25);
  const Eigen::MatrixXd states = simulator.simulate(x0, u, {0.0, 0.0, 0.1, 0.1, 0.2});
  ASSERT_EQ(states.rows(), 5);
  ASSERT_EQ(states.cols(), 2);
  EXPECT_EQ(states.row(0).transpose(), x0);
  EXPECT_EQ(states.row(1).transpose(), x0);
  EXPECT_EQ(states.row(2), states.row(3));
  const Eigen::VectorXd advanced = simulator.advance(x0, u, 0.2);
  EXPECT_LT((advanced - states.row(4).transpose()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(simulator.advance(x0, u, 0.0), x0);
  EXPECT_TRUE(simulator.simulate(x0, u, {}).size() == 0);
  const auto& stats = simulator.last_stats();
  EXPECT_EQ(stats.mode_switches, 0);
  EXPECT_EQ(simulator.state_size(), 2);
  EXPECT_EQ(simulator.input_size(), 1);
  EXPECT_EQ(simulator.model().name(), "msd");
  EXPECT_EQ(simulator.model().switching_function_count(), 0);
  EXPECT_EQ(simulator.model().mode_count(), 1);
}

TEST(MsdSimulation, LooserToleranceIsHonoured) {
  // The same chain at rtol 1e-5 must be visibly less accurate than at the default: the
  // settings reach CVODE.
  const MassSpringDamper<> plant;
  pinnpid::SimulatorSettings loose;
  loose.rtol = 1e-5;
  loose.atol = 1e-7;
  ZohSimulator tight_simulator(plant);
  ZohSimulator loose_simulator(plant, loose);
  const Eigen::Matrix3d augmented = augmented_system(MassSpringDamperParams{});
  const Eigen::Vector2d x0(1.5, -0.5);
  const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, 0.7);
  const Eigen::Vector2d expected = exact_zoh(augmented, x0, 0.7, 0.2);
  const double tight_error = (tight_simulator.advance(x0, u, 0.2) - expected).norm();
  const long tight_steps = tight_simulator.last_stats().steps;
  const double loose_error = (loose_simulator.advance(x0, u, 0.2) - expected).norm();
  const long loose_steps = loose_simulator.last_stats().steps;
  std::printf("rtol 1e-10: error %.2e in %ld steps; rtol 1e-5: error %.2e in %ld steps\n",
              tight_error, tight_steps, loose_error, loose_steps);
  EXPECT_GT(loose_error, 10 * tight_error);
  EXPECT_LT(loose_steps, tight_steps);
}

}  // namespace

namespace {

TEST(MsdSimulation, FloatPlantIsSimulatedThroughTheAdapter) {
  // The adapter converts to the plant's Scalar and back; a float plant gives float accuracy.
  pinnpid::ZohSimulator float_simulator{pinnpid::MassSpringDamper<float>()};
  pinnpid::ZohSimulator double_simulator{pinnpid::MassSpringDamper<double>()};
  const Eigen::VectorXd x0 = Eigen::Vector2d(1.2, -0.3);
  const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, -0.6);
  const Eigen::VectorXd a = float_simulator.advance(x0, u, 0.2);
  const Eigen::VectorXd b = double_simulator.advance(x0, u, 0.2);
  EXPECT_LT((a - b).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT((a - b).cwiseAbs().maxCoeff(), 0.0);  // it really ran in float
}

}  // namespace
