// The paper's closed-loop results, asserted with the committed models in deterministic mode:
// a fixed number of Adam iterations per step instead of the clock, about what the default
// 20 ms budget allows on this machine (manipulator 150, at ~140 us per iteration; MSD 500, where
// the timed runs mostly converge first). The scenarios' defaults otherwise (mu = 0.01, per-step
// gains). Each test prints the numbers the README reports.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>

#include "closed_loop.hpp"

namespace {

using namespace pinnpid::scenarios;

// The paper's formulation: these tests hold the reproduction tables (docs/results.md); the
// default preset's bars are python/tests/test_control_bars.py's.
RunOptions deterministic(const std::string& controller, const std::string& scenario) {
  RunOptions options;
  options.preset = "paper";
  options.controller = controller;
  options.deterministic = true;
  options.max_iterations = scenario.rfind("manipulator", 0) == 0 ? 150 : 500;
  return options;
}

RunResult run(const std::string& scenario, const std::string& controller) {
  return run_scenario(find_scenario(scenario), deterministic(controller, scenario));
}

double max_of(const std::vector<double>& v) {
  double m = 0.0;
  for (double x : v) m = std::isnan(x) ? m : std::max(m, x);
  return m;
}

void print(const RunResult& r) {
  for (const CoordinateMetrics& c : r.metrics.coordinates) {
    std::printf("%s / %s x%d: IAE %.4g; per step: settling", r.scenario.c_str(), r.controller.c_str(), c.index, c.iae);
    for (double v : c.settling_time) std::printf(" %.3g", v);
    std::printf(" s; overshoot");
    for (double v : c.overshoot) std::printf(" %.3g", v);
    std::printf("; max |e| from 2 s");
    for (double v : c.max_error_after_2s) std::printf(" %.3g", v);
    std::printf("; from 5 s");
    for (double v : c.max_error_after_5s) std::printf(" %.3g", v);
    std::printf("; steady-state");
    for (double v : c.steady_state_error) std::printf(" %.3g", v);
    std::printf("\n");
  }
  if (!r.metrics.stability_margin.empty()) {
    std::printf("%s / %s: smallest stability margin %.4g, mean gain crossover %.4g rad/s\n", r.scenario.c_str(),
                r.controller.c_str(), r.metrics.min_stability_margin, r.metrics.mean_crossover_rad_s);
  }
}

TEST(PaperResults, ManipulatorRegulationAdaptiveBeatsThePaperBy20Percent) {
  const RunResult r = run("manipulator-regulation", "adaptive");
  print(r);
  const auto& alpha = r.metrics.coordinates[0];
  const auto& beta = r.metrics.coordinates[1];
  EXPECT_LE(alpha.settling_time[0], 0.8 * 5.43);  // paper: 5.43 s
  EXPECT_LE(beta.settling_time[0], 0.8 * 11.26);  // paper: 11.26 s
  EXPECT_LT(alpha.steady_state_error[0], 1e-2);   // paper: error floor ~1e-2
  EXPECT_LT(beta.steady_state_error[0], 1e-2);
}

TEST(PaperResults, ManipulatorRegulationFixedPidIsReported) {
  const RunResult r = run("manipulator-regulation", "fixed");
  print(r);  // paper: 38.39 s / 36.18 s; see the README for why this plant settles faster
  EXPECT_TRUE(std::isfinite(r.metrics.coordinates[0].settling_time[0]));
}

TEST(PaperResults, ManipulatorServoAdaptiveTracksWithLittleOvershoot) {
  const Scenario& sc = find_scenario("manipulator-servo");
  const RunResult r = run("manipulator-servo", "adaptive");
  print(r);
  const auto& alpha = r.metrics.coordinates[0];
  for (std::size_t s = 1; s < alpha.step_times.size(); ++s) {
    const double size = std::fabs(sc.reference_at(alpha.step_times[s])(0) - sc.reference_at(alpha.step_times[s - 1])(0));
    EXPECT_LT(alpha.overshoot[s] * size, 0.1) << "step at " << alpha.step_times[s] << " s";  // rad
    EXPECT_LT(alpha.steady_state_error[s], 0.02) << "step at " << alpha.step_times[s] << " s";
  }
  EXPECT_LT(max_of(r.metrics.coordinates[1].steady_state_error), 0.02);
}

// The paper's controller acts on the raw measurement: the 3 % multiplicative sensor noise
// (sigma 0.015 at |z| = 0.5) goes straight into the PID law and into the initial state of every
// rollout, and misses "error within 1e-2 within 5 s after each step" (README). Asserted for it:
// the steady-state error under noise (paper: 1e-2..1e-3), and the 5 s bound's neighbourhood on
// the same scenario without sensor noise.
TEST(PaperResults, MsdServoAdaptiveOnTheRawMeasurementTracksWithinTheNoiseFloor) {
  const RunResult r = run("msd-servo", "adaptive");
  print(r);
  for (double e : r.metrics.coordinates[0].steady_state_error) EXPECT_LT(e, 1.5e-2);
  RunOptions quiet = deterministic("adaptive", "msd-servo");
  quiet.noise = 0.0;
  const RunResult clean = run_scenario(find_scenario("msd-servo"), quiet);
  print(clean);
  for (double e : clean.metrics.coordinates[0].max_error_after_5s) EXPECT_LT(e, 1.5e-2);
  const RunResult fixed = run("msd-servo", "fixed");
  print(fixed);
}

// The bound met: the controller acts on the estimate of a constant-gain observer on its PINN
// (state gain 0.02, output-disturbance gain 0.02; AdaptivePidSettings::estimator) with mu =
// 1e-3. The observer averages the noise through the model (the input's standard deviation at
// the third step drops ~10x); the smaller mu lets the integral gain hold the -0.5 input that
// the spring needs at z = -0.5 instead of trading a steady offset for a smaller ||F||^2 (mu =
// 1e-2 leaves 0.9-1.6e-2 at the third step). Three noise seeds, each step of each.
TEST(PaperResults, MsdServoAdaptiveWithTheEstimatorIsWithinOneCentimetreFiveSecondsAfterEachStep) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    RunOptions options = deterministic("adaptive", "msd-servo");
    options.seed = seed;
    options.estimator_state_gain = 0.02;
    options.estimator_disturbance_gain = 0.02;
    options.regularization = 1e-3;
    const RunResult r = run_scenario(find_scenario("msd-servo"), options);
    std::printf("seed %d: ", static_cast<int>(seed));
    print(r);
    const auto& z = r.metrics.coordinates[0];
    for (std::size_t s = 0; s < z.max_error_after_5s.size(); ++s) {
      EXPECT_LT(z.max_error_after_5s[s], 1e-2) << "seed " << seed << ", step at " << z.step_times[s] << " s";
    }
  }
}

TEST(PaperResults, MsdStableVariantKeepsAPositiveMarginAndStaysBounded) {
  const RunResult r = run("msd-servo-stable", "adaptive");
  print(r);
  EXPECT_GT(r.metrics.min_stability_margin, 0.0);  // at every step
  const RunResult unconstrained = run("msd-servo", "adaptive");
  print(unconstrained);  // paper: margin negative after 20 s, mean crossover 1.15 rad/s
  const RunResult frozen = run("msd-frozen-disturbance-stable", "adaptive");
  print(frozen);
  double largest = 0.0;
  for (const TrajectoryRow& row : frozen.rows) largest = std::max(largest, row.x.cwiseAbs().maxCoeff());
  std::printf("msd-frozen-disturbance-stable: largest |x| %.3g\n", largest);
  EXPECT_LT(largest, 2.0);  // bounded, inside the model's state box
  const RunResult frozen_unconstrained = run("msd-frozen-disturbance", "adaptive");
  print(frozen_unconstrained);
}

}  // namespace
