// Closed-loop bounds of the plants added after the paper's two (docs/plants.md), with their
// committed models in deterministic mode: the adaptive controller (a fixed iteration count per
// step, ITERATIONS, about what its default budget allows) against the PIDs it would replace on
// the same CVODE plant. Bounds leave margin over what the committed models reach (printed).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "closed_loop.hpp"

namespace {

using namespace pinnpid::scenarios;

// Adam iterations per step: the dc-motor's 5 ms budget allows about 190 on this
// project's 2-core machine; the two-tank scenarios stop at their own 300 first.
constexpr int kDcMotorIterations = 200;
constexpr int kTwoTankIterations = 300;

double iae_of(const std::string& scenario, const std::string& controller, RunResult* kept = nullptr,
              RunOptions options = {}) {
  options.preset = "paper";  // the rows of docs/results.md these tests hold; the default's bars: test_control_bars.py
  options.controller = controller;
  options.deterministic = true;
  options.max_iterations = scenario.rfind("dc-motor", 0) == 0 ? kDcMotorIterations : kTwoTankIterations;
  RunResult r = run_scenario(find_scenario(scenario), options);
  double iae = 0.0;
  for (const CoordinateMetrics& c : r.metrics.coordinates) iae += c.iae;
  std::printf("%s / %s: IAE %.4g, input total variation %.4g\n", scenario.c_str(), controller.c_str(), iae,
              r.metrics.input_total_variation.at(0));
  if (kept) *kept = std::move(r);
  return iae;
}

// Every applied input finite and inside the scenario's box.
void expect_admissible_inputs(const RunResult& r) {
  const Scenario& sc = find_scenario(r.scenario);
  for (std::size_t k = 0; k + 1 < r.rows.size(); ++k) {
    const Eigen::VectorXd& u = r.rows[k].input;
    ASSERT_TRUE(u.allFinite()) << "step " << k;
    ASSERT_TRUE((u.array() >= sc.input_lower.array()).all() && (u.array() <= sc.input_upper.array()).all())
        << "step " << k;
  }
}

// The adaptive controller's IAE on `scenario` within `of_fixed` x the fixed (SIMC) PID's and, where
// `of_tuned` > 0, `of_tuned` x the grid-tuned PID's; every input admissible.
void expect_adaptive_within(const std::string& scenario, double of_fixed, double of_tuned) {
  RunResult adaptive_run;
  const double adaptive = iae_of(scenario, "adaptive", &adaptive_run);
  expect_admissible_inputs(adaptive_run);
  EXPECT_LE(adaptive, of_fixed * iae_of(scenario, "fixed"));
  if (of_tuned > 0.0) {
    EXPECT_LE(adaptive, of_tuned * iae_of(scenario, "tuned"));
  }
}

TEST(LaterPlantResults, DcMotorServoAdaptiveMatchesTheTunedPid) {
  expect_adaptive_within("dc-motor-servo", 0.5, 1.05);  // 0.5: the SIMC PID's friction hunting
}

TEST(LaterPlantResults, TwoTankLevelsAdaptiveMatchesTheTunedPid) {
  expect_adaptive_within("two-tank-levels", 0.7, 1.1);
}

TEST(LaterPlantResults, TwoTankDisturbanceAdaptiveRejectsTheInflowBetterThanTheSimcPid) {
  // Not bounded against the tuned PID: the paper's formulation leaves an offset under the
  // inflow its model does not know (docs/results.md, the two-tank table; the model bias below
  // removes it).
  expect_adaptive_within("two-tank-disturbance", 0.5, 0.0);
}

// The estimator's model bias (state gain 1: the measurement; bias gain 0.3) learns the unknown
// inflow as a persistent model error: the offset after the inflow step goes (measured here)
// from 0.44 to 0.07 cm and the IAE from 254 to 178, 1.08 x the grid-tuned PID's.
TEST(LaterPlantResults, TwoTankDisturbanceWithTheModelBiasLeavesNoOffset) {
  RunResult paper_run, bias_run;
  const double paper = iae_of("two-tank-disturbance", "adaptive", &paper_run);
  RunOptions with_bias;
  with_bias.estimator_state_gain = 1.0;
  with_bias.estimator_model_bias_gain = 0.3;
  const double bias = iae_of("two-tank-disturbance", "adaptive", &bias_run, with_bias);
  expect_admissible_inputs(bias_run);
  const double paper_offset = paper_run.metrics.coordinates.at(0).late_error.at(1);
  const double bias_offset = bias_run.metrics.coordinates.at(0).late_error.at(1);
  std::printf("late error after the inflow step [cm]: paper %.4g, with the model bias %.4g\n", paper_offset, bias_offset);
  EXPECT_LE(bias_offset, 0.15);  // cm, about the 1 % sensor noise of a 10 cm level
  EXPECT_LE(bias_offset, 0.35 * paper_offset);
  EXPECT_LE(bias, 0.8 * paper);
  EXPECT_LE(bias, 1.2 * iae_of("two-tank-disturbance", "tuned"));
}

}  // namespace
