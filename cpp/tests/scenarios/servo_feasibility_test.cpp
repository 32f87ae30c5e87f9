// Whether the servo target ("error < 0.02 rad within 2 s after each step") is reachable
// at all on the manipulator with |u| <= 0.48 and a 0.2 s zero-order hold, whatever the
// controller: the input sequence over the 2 s after a step that brings alpha closest to its new
// reference at 2 s, on the exact plant model (PlantFlow, the nominal-mpc model), by Ipopt from 8
// starting sequences (zero, the four constant corners of the input box, three seeded random
// ones). Each step starts at rest at the previous reference, the most favourable start. Being
// within the band at 2 s is necessary for being within it from 2 s on, so a smallest reachable
// error above 0.02 rad shows the target unreachable (Ipopt finds local optima; eight starts are
// evidence, not a proof). The test also finds the earliest sample at which the band is reachable
// and the closest approach at rest (alpha error and velocity both small).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "input_sequence_mpc.hpp"
#include "pinnpid/plants/plant_flow.hpp"
#include "pinnpid/plants/two_link_manipulator.hpp"
#include "scenario.hpp"

namespace {

using namespace pinnpid::scenarios;
using Flow = pinnpid::PlantFlow<pinnpid::TwoLinkManipulator<double>>;

struct Approach {
  double error = 1e9;     // |alpha(T) - target|
  double velocity = 0.0;  // |d alpha / dt (T)|
};

// The best end state over the starts, with T = intervals * dT: the smallest |alpha(T) - target|
// (velocity_weight 0), or the smallest e^2 + velocity_weight v^2 (at rest: v in rad/s).
Approach closest_approach(const Flow& flow, const Scenario& sc, double from, double to, int intervals,
                          double velocity_weight = 0.0) {
  InputSequenceMpcSettings s;
  s.horizon = intervals;
  s.dt = sc.dt;
  s.state_weight = Eigen::VectorXd::Zero(4);
  s.terminal_weight = Eigen::VectorXd::Zero(4);
  s.terminal_weight(0) = 1.0;
  s.terminal_weight(2) = velocity_weight;
  s.input_weight = Eigen::VectorXd::Zero(2);
  s.input_lower = sc.input_lower;
  s.input_upper = sc.input_upper;
  s.max_iterations = 500;
  s.tolerance = 1e-12;
  InputSequenceMpc<Flow> mpc(flow, s);
  Eigen::VectorXd x0 = Eigen::VectorXd::Zero(4);
  x0(0) = from;
  Eigen::MatrixXd reference = Eigen::MatrixXd::Zero(4, intervals + 1);
  reference.row(0).setConstant(to);
  const std::size_t count = static_cast<std::size_t>(2 * intervals);
  std::vector<std::vector<double>> starts;
  starts.emplace_back(count, 0.0);
  for (double a : {-1.0, 1.0}) {
    for (double b : {-1.0, 1.0}) {
      std::vector<double> u(count);
      for (std::size_t k = 0; k < count; ++k) u[k] = (k % 2 == 0 ? a * sc.input_upper(0) : b * sc.input_upper(1));
      starts.push_back(u);
    }
  }
  std::mt19937 rng(20261213);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  for (int r = 0; r < 3; ++r) {
    std::vector<double> u(count);
    for (std::size_t k = 0; k < count; ++k) u[k] = uniform(rng) * sc.input_upper(static_cast<Eigen::Index>(k % 2));
    starts.push_back(u);
  }
  Approach best;
  double best_objective = 1e18;
  for (const auto& start : starts) {
    mpc.solve_from(x0, reference, start);
    const Eigen::VectorXd end = mpc.predicted_state(intervals);
    const double e = std::fabs(end(0) - to), v = std::fabs(end(2));
    const double objective = e * e + velocity_weight * v * v;
    if (objective < best_objective) {
      best_objective = objective;
      best = {e, v};
    }
  }
  return best;
}

TEST(ServoFeasibility, TheTwoRadianStepCannotReachTheBandWithinTwoSeconds) {
  const Scenario& sc = find_scenario("manipulator-servo");
  const Flow flow;
  const double band = 0.02;
  const int two_seconds = static_cast<int>(std::lround(2.0 / sc.dt));
  struct Step {
    double from, to;
  };
  const Step steps[] = {{0.0, 1.0}, {1.0, -1.0}, {-1.0, 0.5}, {0.5, 0.0}};
  for (const Step& step : steps) {
    const Approach at_two = closest_approach(flow, sc, step.from, step.to, two_seconds);
    int earliest = two_seconds;
    Approach at_earliest = at_two;
    while (earliest < 25 && at_earliest.error > band) {
      at_earliest = closest_approach(flow, sc, step.from, step.to, ++earliest);
    }
    // Arriving at rest: staying in the band needs the velocity near zero as well.
    const Approach at_rest = closest_approach(flow, sc, step.from, step.to, two_seconds, 1.0);
    std::printf("alpha step %+.1f -> %+.1f rad: closest |e| at 2 s %.4f rad (band 0.02 first reachable at %.1f s); "
                "closest at rest (min e^2 + v^2): |e| %.4f rad, |d alpha/dt| %.4f rad/s\n",
                step.from, step.to, at_two.error, earliest * sc.dt, at_rest.error, at_rest.velocity);
    if (std::fabs(step.to - step.from) >= 2.0) {
      // The 2 rad step cannot even pass through the band at 2 s.
      EXPECT_GT(at_two.error, band) << step.from << " -> " << step.to;
    }
  }
}

}  // namespace
