// Two coupled tanks (pinnpid/plants/two_tank.hpp): its right-hand side, regularised root and
// Jacobians, and CVODE on it against independent solutions: Torricelli's closed-form draining
// and filling of a tank, the exact steady states, the mass balance along a trajectory, PlantFlow's
// RK4 over one interval, and the state box's invariance.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <utility>
#include <vector>

#include "pinnpid/plants/named_parameters.hpp"
#include "pinnpid/plants/plant_flow.hpp"
#include "pinnpid/plants/two_tank.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"

namespace {

using pinnpid::TwoTank;
using pinnpid::TwoTankParams;
using pinnpid::ZohSimulator;
using Tanks = TwoTank<double>;

constexpr double kDt = 5.0;  // the registration's control interval

Eigen::Vector2d random_state(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> level(0.0, 20.0);
  return {level(rng), level(rng)};
}

Tanks::Input random_input(std::mt19937_64& rng) {
  return Tanks::Input::Constant(std::uniform_real_distribution<double>(0.0, 4.0)(rng));
}

// The levels as a runtime-sized vector, element by element (GCC 12's -Warray-bounds flags
// Eigen's AVX copy of a fixed 2-vector into a VectorXd, a false positive).
Eigen::VectorXd levels(double lower, double upper) {
  Eigen::VectorXd x(2);
  x << lower, upper;
  return x;
}
Eigen::VectorXd levels(const Eigen::Vector2d& x) { return levels(x(0), x(1)); }

// Outflow coefficient a sqrt(2 g) [cm^2.5 / s].
double outlet(double area, const TwoTankParams& p) { return area * std::sqrt(2.0 * p.gravity); }

TEST(TwoTank, RightHandSideIsTorricelliWithTheRegularisedRoot) {
  TwoTankParams p;
  p.pump_dead_zone = 0.3;
  p.leak_area = 0.01;
  p.inflow_disturbance = 1.5;
  const Tanks plant(p);
  const Eigen::Vector2d x(7.0, 12.0);  // [h_l, h_u]
  const Tanks::Input u = Tanks::Input::Constant(2.5);
  const double eps2 = p.regularization_level * p.regularization_level;
  const auto root = [&](double h) { return h / std::pow(h * h + eps2, 0.25); };
  const double q_upper = outlet(p.upper_outlet_area, p) * root(x(1));
  const double q_lower = outlet(p.lower_outlet_area + p.leak_area, p) * root(x(0));
  const Eigen::Vector2d f = plant.f(x, u);
  EXPECT_NEAR(f(0), (q_upper - q_lower + 1.5) / p.lower_area, 1e-14);
  EXPECT_NEAR(f(1), (p.pump_gain * (2.5 - 0.3) - q_upper) / p.upper_area, 1e-14);
  // Below the dead zone the pump delivers nothing (and dfdu is 0 there).
  EXPECT_EQ(plant.pump_flow(0.2), 0.0);
  EXPECT_EQ(plant.dfdu(x, Tanks::Input::Constant(0.2))(1), 0.0);
  EXPECT_STREQ(Tanks::name(), "two-tank");
}

// r(h) = h / (h^2 + eps^2)^(1/4): sqrt(h) within eps^2 / (4 h^2) at the operating levels,
// odd, and of finite slope 1 / sqrt(eps) at an empty tank.
TEST(TwoTank, RegularisedRootIsTheSquareRootAwayFromEmpty) {
  const Tanks plant;
  const double eps = TwoTankParams{}.regularization_level;
  for (double h : {2.5, 5.0, 10.0, 18.0}) {
    const double relative = std::abs(plant.root(h) - std::sqrt(h)) / std::sqrt(h);
    EXPECT_LT(relative, 1.01 * eps * eps / (4 * h * h)) << h;
    EXPECT_GT(relative, 0.99 * eps * eps / (4 * h * h) - 1e-15) << h;
  }
  std::printf("regularised root vs sqrt: relative error %.1e at 10 cm, %.1e at 2.5 cm, %.1e at 0.1 cm\n",
              std::abs(plant.root(10.0) / std::sqrt(10.0) - 1), std::abs(plant.root(2.5) / std::sqrt(2.5) - 1),
              std::abs(plant.root(0.1) / std::sqrt(0.1) - 1));
  EXPECT_EQ(plant.root(0.0), 0.0);
  EXPECT_NEAR(plant.root(-0.02), -plant.root(0.02), 1e-16);
  EXPECT_NEAR(plant.root_slope(0.0), 1 / std::sqrt(eps), 1e-12);
  double steepest = 0.0;
  for (int i = -100; i <= 2000; ++i) steepest = std::max(steepest, plant.root_slope(0.01 * i));
  EXPECT_NEAR(steepest, 1 / std::sqrt(eps), 1e-12);  // the largest slope is at h = 0
}

TEST(TwoTank, JacobiansMatchFiniteDifferences) {
  TwoTankParams p;
  p.leak_area = 0.02;  // the leak's column too
  const Tanks plant(p);
  std::mt19937_64 rng(21);
  double worst = 0.0;
  for (int trial = 0; trial < 400; ++trial) {
    Eigen::Vector2d x = random_state(rng);
    // A quarter of the points where the root is regularised, a little below 0 included (a
    // CVODE overshoot of an emptying tank).
    if (trial % 4 == 0) x(trial % 8 == 0 ? 0 : 1) = std::uniform_real_distribution<double>(-0.05, 0.3)(rng);
    const Tanks::Input u = random_input(rng);
    const Eigen::Matrix2d jx = plant.dfdx(x, u);
    const Eigen::Vector2d ju = plant.dfdu(x, u);
    // Central differences with h = 1e-6 cm: truncation h^2 r''' / 6 (r''' ~ eps^-5/2 = 1.8e3 at
    // an empty tank, so ~3e-10) and rounding 1e-16 |f| / h ~ 1e-10, against slopes of ~0.01-1.
    const double h = 1e-6;
    for (int j = 0; j < 2; ++j) {
      Eigen::Vector2d e = Eigen::Vector2d::Zero();
      e(j) = h;
      const Eigen::Vector2d fd = (plant.f(x + e, u) - plant.f(x - e, u)) / (2 * h);
      const double err = (jx.col(j) - fd).cwiseAbs().maxCoeff() / (1 + jx.col(j).cwiseAbs().maxCoeff());
      worst = std::max(worst, err);
      EXPECT_LT(err, 1e-7) << "column " << j << " at " << x.transpose();
    }
    const Eigen::Vector2d fd_u =
        (plant.f(x, u + Tanks::Input::Constant(h)) - plant.f(x, u - Tanks::Input::Constant(h))) / (2 * h);
    EXPECT_LT((ju - fd_u).cwiseAbs().maxCoeff(), 1e-8);
  }
  std::printf("two-tank Jacobian vs central differences: max relative error %.2e\n", worst);  // measured 1.1e-10
  // The pump at the lower bound of its box: the right derivative (into the box).
  EXPECT_DOUBLE_EQ(plant.dfdu(Eigen::Vector2d(5, 5), Tanks::Input::Zero())(1), p.pump_gain / p.upper_area);
}

TEST(TwoTank, FloatInstantiationAgreesWithDouble) {
  const Tanks plant;
  const TwoTank<float> plant_float;
  std::mt19937_64 rng(22);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector2d x = random_state(rng);
    const Tanks::Input u = random_input(rng);
    const Eigen::Vector2d f = plant.f(x, u);
    const Eigen::Vector2f f_float = plant_float.f(x.cast<float>(), u.cast<float>());
    // f is a difference of flows of up to ~14 cm^3/s over 28 cm^2: float's 6e-8 relative
    // rounding of each flow gives ~1e-8 cm/s, far below 1e-6.
    EXPECT_LT((f_float.cast<double>() - f).cwiseAbs().maxCoeff(), 1e-6);
    const Eigen::Matrix2d j = plant.dfdx(x, u);
    EXPECT_LT((plant_float.dfdx(x.cast<float>(), u.cast<float>()).cast<double>() - j).cwiseAbs().maxCoeff(),
              1e-6 * (1 + j.cwiseAbs().maxCoeff()));
  }
}

TEST(TwoTank, ParametersUnderStableNames) {
  const auto values = pinnpid::named_values(TwoTankParams{});
  ASSERT_EQ(values.size(), 10u);
  EXPECT_EQ(values.front().first, "upper_area");
  EXPECT_EQ(values.back().first, "regularization_level");
  TwoTankParams p;
  EXPECT_TRUE(pinnpid::set_named_value(p, "inflow_disturbance", 3.0));
  EXPECT_EQ(p.inflow_disturbance, 3.0);
  // One-sided pump box; levels 0..20 cm.
  EXPECT_EQ(Tanks::input_box().lower(0), 0.0);
  EXPECT_EQ(Tanks::input_box().upper(0), 4.0);
  EXPECT_EQ(Tanks::state_box().upper, Eigen::Vector2d(20, 20));
}

// The steady levels: f(steady_state(v), v) = 0 to rounding, equal levels of the equal tanks,
// 1.135 v^2 cm without the regularisation; with a leak and an inflow the lower one moves.
TEST(TwoTank, SteadyStatesAreFixedPoints) {
  const TwoTankParams p;
  const Tanks plant(p);
  for (double v : {0.5, 1.0, 2.97, 4.0}) {
    const Eigen::Vector2d x = plant.steady_state(v);
    EXPECT_LT(plant.f(x, Tanks::Input::Constant(v)).cwiseAbs().maxCoeff(), 1e-14) << v;
    EXPECT_NEAR(x(0), x(1), 1e-12);
    const double unregularised = std::pow(p.pump_gain * v / outlet(p.upper_outlet_area, p), 2);
    EXPECT_NEAR(unregularised / (v * v), 1.1347, 1e-4);
    EXPECT_NEAR(x(0), unregularised, 0.51 * p.regularization_level * p.regularization_level / unregularised) << v;
  }
  EXPECT_NEAR(plant.steady_state(4.0)(0), 18.155, 1e-3);  // below the box's 20 cm
  TwoTankParams disturbed = p;
  disturbed.leak_area = 0.02;
  disturbed.inflow_disturbance = 3.0;
  const Tanks other(disturbed);
  const Eigen::Vector2d x = other.steady_state(2.0);
  EXPECT_LT(other.f(x, Tanks::Input::Constant(2.0)).cwiseAbs().maxCoeff(), 1e-14);
}

// Torricelli in closed form (regularisation 1e-6 cm, negligible at these levels: eps^2 / (4 h^2)
// < 1e-12): a draining tank, A h' = -c sqrt(h), has sqrt(h(t)) = sqrt(h0) - c t / (2 A); a tank
// filled at a constant rate q, A h' = q - c sqrt(h), has with y = sqrt(h)
// t(y) = (2 A / c) [(y0 - y) + (q / c) ln((q - c y0) / (q - c y))]. CVODE's upper tank over 10
// chained intervals against both (the lower tank has no closed form).
TEST(TwoTankSimulation, UpperTankMatchesTorricelliInClosedForm) {
  TwoTankParams p;
  p.regularization_level = 1e-6;
  const Tanks plant(p);
  ZohSimulator simulator(plant);
  const double c = outlet(p.upper_outlet_area, p), A = p.upper_area;
  // Draining from 16 cm with the pump off: empty after 2 A sqrt(16) / c = 71 s; 50 s here.
  Eigen::VectorXd x = levels(5.0, 16.0);  // [h_l, h_u]
  double drain_error = 0.0;
  for (int k = 1; k <= 10; ++k) {
    x = simulator.advance(x, Eigen::VectorXd::Zero(1), kDt);
    const double exact = std::pow(4.0 - c * k * kDt / (2 * A), 2);
    drain_error = std::max(drain_error, std::abs(x(1) - exact));
  }
  // Filling from 2 cm at 3.5 V (steady 13.9 cm): the time the closed form gives for CVODE's
  // levels against the elapsed time.
  const double q = p.pump_gain * 3.5;
  x = levels(5.0, 2.0);
  const double y0 = std::sqrt(2.0);
  double fill_error = 0.0;
  for (int k = 1; k <= 10; ++k) {
    x = simulator.advance(x, Eigen::VectorXd::Constant(1, 3.5), kDt);
    const double y = std::sqrt(x(1));
    const double t = (2 * A / c) * ((y0 - y) + (q / c) * std::log((q - c * y0) / (q - c * y)));
    // A time error dt is a level error h' dt (h' ~ 0.1-0.3 cm/s here).
    fill_error = std::max(fill_error, std::abs(t - k * kDt) * std::abs(plant.f(x, Eigen::VectorXd::Constant(1, 3.5))(1)));
  }
  std::printf("upper tank vs Torricelli over 50 s: draining max error %.2e cm, filling %.2e cm\n", drain_error,
              fill_error);
  // rtol 1e-10 of levels ~10 cm over 10 restarts, with headroom for the error's growth.
  EXPECT_LT(drain_error, 1e-7);  // measured 4.9e-9
  EXPECT_LT(fill_error, 1e-7);   // measured 4.6e-9
}

// At constant voltage both levels settle to steady_state(v) (the nonlinear lags are ~56-75 s;
// 3000 s is 40 of them).
TEST(TwoTankSimulation, ConstantVoltageReachesTheSteadyState) {
  const Tanks plant;
  ZohSimulator simulator(plant);
  for (double v : {1.0, 2.97, 4.0}) {
    Eigen::VectorXd x = levels(20.0, 0.0);
    for (int k = 0; k < 600; ++k) x = simulator.advance(x, Eigen::VectorXd::Constant(1, v), kDt);
    EXPECT_LT((x - levels(plant.steady_state(v))).cwiseAbs().maxCoeff(), 1e-6) << v;
  }
}

// The stored volume A_u h_u + A_l h_l changes by the pump's and the disturbance's inflow minus
// the lower tank's outflow: over each interval of a trajectory (CVODE's dense output at 401
// points, Simpson's rule on the outflow) the two agree to the integration tolerance.
TEST(TwoTankSimulation, VolumeFollowsTheMassBalance) {
  TwoTankParams p;
  p.leak_area = 0.02;
  p.inflow_disturbance = 1.0;
  const Tanks plant(p);
  ZohSimulator simulator(plant);
  std::vector<double> times;
  const int points = 401;
  for (int i = 0; i < points; ++i) times.push_back(kDt * i / (points - 1));
  std::mt19937_64 rng(23);
  Eigen::VectorXd x = levels(15.0, 0.5);
  double worst = 0.0;
  for (int k = 0; k < 40; ++k) {
    const Eigen::VectorXd u = random_input(rng);
    const Eigen::MatrixXd states = simulator.simulate(x, u, times);
    double outflow = 0.0;  // Simpson's rule
    for (int i = 0; i < points; ++i) {
      const double weight = (i == 0 || i == points - 1) ? 1.0 : (i % 2 ? 4.0 : 2.0);
      outflow += weight * plant.lower_outflow(states(i, 0));
    }
    outflow *= (kDt / (points - 1)) / 3.0;
    const Eigen::VectorXd end = states.bottomRows<1>().transpose();
    const double balance = (plant.pump_flow(u(0)) + p.inflow_disturbance) * kDt - outflow;
    worst = std::max(worst, std::abs(plant.volume(end) - plant.volume(x) - balance));
    x = end;
  }
  std::printf("two-tank mass balance over 40 intervals: max error %.2e cm^3\n", worst);
  // Volumes of ~300-1000 cm^3 at rtol 1e-10 (~1e-7 cm^3); Simpson's error (dT/400)^4 times the
  // outflow's 4th derivative is far below that.
  EXPECT_LT(worst, 1e-6);  // measured 1.3e-7
}

// PlantFlow (the nominal MPC's model: 50 RK4 steps per interval) agrees with CVODE over one dT
// from random states of the box, the regularised region near empty tanks included.
TEST(TwoTankSimulation, PlantFlowRk4MatchesCvodeOverOneInterval) {
  const Tanks plant;
  ZohSimulator simulator(plant);
  using Flow = pinnpid::PlantFlow<Tanks>;
  const Flow flow(plant);
  Flow::Workspace workspace;
  std::mt19937_64 rng(24);
  double worst = 0.0, worst_low = 0.0;
  for (int trial = 0; trial < 300; ++trial) {
    Eigen::Vector2d x = random_state(rng);
    const bool low = trial % 3 == 0;
    if (low) x(trial % 2) = std::uniform_real_distribution<double>(0.0, 0.3)(rng);
    const Tanks::Input u = random_input(rng);
    Flow::Input z;
    z << kDt, x, u;
    Flow::Output y;
    flow.forward(z, y, workspace);
    const double error = (levels(y) - simulator.advance(levels(x), u, kDt)).cwiseAbs().maxCoeff();
    (low ? worst_low : worst) = std::max(low ? worst_low : worst, error);
  }
  std::printf("PlantFlow (50 RK4 steps) vs CVODE over dT = %.0f s: max error %.2e cm, %.2e cm from near-empty tanks\n",
              kDt, worst, worst_low);
  // RK4's step dT / 50 = 0.1 s: h^4 times the flow's 5th derivative, ~(0.1 * 0.5 /s)^5 of a
  // level change at the operating levels; near empty the root's higher derivatives grow
  // (~eps^-(k-1/2)) within ~eps of 0, so the bound there is looser.
  EXPECT_LT(worst, 1e-6);      // measured 9.9e-8
  EXPECT_LT(worst_low, 5e-6);  // measured 7.1e-7
}

// The state box is invariant under every admissible input: on each face f points inwards (or
// along it), and CVODE from the box's corners under v = 0 and v = 4 V stays inside (up to
// the integration tolerance at an emptying tank).
TEST(TwoTankSimulation, StateBoxIsInvariantUnderAdmissibleInputs) {
  const Tanks plant;
  const auto box = Tanks::state_box();
  for (double v : {0.0, 4.0}) {
    const Tanks::Input u = Tanks::Input::Constant(v);
    for (int i = 0; i <= 100; ++i) {
      const double h = 0.2 * i;
      // [h_l, h_u]: each face at 20 cm (at 0) with the other level anywhere in the box.
      EXPECT_LE(plant.f(Eigen::Vector2d(20.0, h), u)(0), 0.0) << v << " " << h;
      EXPECT_LE(plant.f(Eigen::Vector2d(h, 20.0), u)(1), 0.0) << v << " " << h;
      EXPECT_GE(plant.f(Eigen::Vector2d(0.0, h), u)(0), 0.0) << v << " " << h;
      EXPECT_GE(plant.f(Eigen::Vector2d(h, 0.0), u)(1), 0.0) << v << " " << h;
    }
  }
  // The margin at v_max: the upper outflow at 20 cm exceeds the pump's 13.4 cm^3/s.
  EXPECT_GT(plant.upper_outflow(20.0), plant.pump_flow(4.0) * 1.04);
  ZohSimulator simulator(plant);
  double lowest = 0.0, highest = 0.0;
  for (const auto& [lower, upper] : {std::pair{0.0, 0.0}, std::pair{20.0, 0.0}, std::pair{0.0, 20.0}, std::pair{20.0, 20.0}}) {
    for (double v : {0.0, 4.0}) {
      Eigen::VectorXd x = levels(lower, upper);
      for (int k = 0; k < 200; ++k) {
        x = simulator.advance(x, Eigen::VectorXd::Constant(1, v), kDt);
        lowest = std::min(lowest, x.minCoeff());
        highest = std::max(highest, x.maxCoeff());
      }
    }
  }
  std::printf("two-tank from the box's corners at 0 and 4 V: levels within [%.2e, %.4f] cm\n", lowest, highest);
  EXPECT_GE(lowest, -1e-9);
  EXPECT_LE(highest, box.upper.maxCoeff());
}

}  // namespace
