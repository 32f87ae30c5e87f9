// The scenario runner: metric definitions on hand-made trajectories, the frozen-loop analysis
// against a brute-force evaluation, the CSV layout, and bit-identical deterministic runs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "closed_loop.hpp"
#include "pinnpid/weight_file.hpp"

namespace {

using namespace pinnpid::scenarios;

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

Eigen::VectorXd vec2(double a, double b) {
  Eigen::VectorXd v(2);
  v << a, b;
  return v;
}

TEST(ScenarioMetrics, SettlingOvershootAndIntegralsOfAKnownTrajectory) {
  Scenario sc = find_scenario("msd-servo");
  sc.duration = 4.0;
  sc.reference = {{0.0, vec2(0.0, 0.0)}, {2.0, vec2(1.0, 0.0)}};
  sc.x0 = vec2(-1.0, 0.0);
  // x(t): -1 until 0.4 s, then 0 (settled in segment 0 at 0.4 s); in segment 1 it overshoots to
  // 1.2 at 2.2 s and settles at 1.0 from 2.6 s.
  std::vector<TrajectoryRow> rows;
  for (int k = 0; k <= 20; ++k) {
    TrajectoryRow row;
    row.t = 0.2 * k;
    double x = row.t < 0.4 - 1e-9 ? -1.0 : 0.0;
    if (row.t >= 2.0 - 1e-9) x = std::fabs(row.t - 2.2) < 1e-9 ? 1.2 : (row.t < 2.6 - 1e-9 ? 0.9 : 1.0);
    row.x = vec2(x, 0.0);
    row.reference = sc.reference_at(row.t);
    row.input = Eigen::VectorXd::Constant(1, k % 2 ? 0.5 : -0.5);  // a chattering input
    row.status = "converged";
    rows.push_back(row);
  }
  const RunMetrics m = compute_metrics(sc, rows);
  ASSERT_EQ(m.coordinates.size(), 1u);
  const CoordinateMetrics& c = m.coordinates[0];
  ASSERT_EQ(c.settling_time.size(), 2u);
  EXPECT_NEAR(c.settling_time[0], 0.4, 1e-12);
  EXPECT_NEAR(c.settling_time[1], 0.6, 1e-12);
  EXPECT_NEAR(c.overshoot[1], 0.2, 1e-12);
  EXPECT_NEAR(c.overshoot[0], 0.0, 1e-12);  // x never passes 0 from below
  // IAE over the 20 steps (not the end row): |e| = 1 at t = 0 and 0.2, then 0.1, 0.2, 0.1 at
  // t = 2.0, 2.2, 2.4.
  EXPECT_NEAR(c.iae, 0.2 * (1 + 1 + 0.1 + 0.2 + 0.1), 1e-12);
  EXPECT_NEAR(c.ise, 0.2 * (1 + 1 + 0.01 + 0.04 + 0.01), 1e-12);
  EXPECT_NEAR(c.max_error_after_2s[1], 0.0, 1e-12);
  // Mean |e| over the last 5 s of each segment (here the whole 2 s segments; the last one also
  // holds the end row at 4 s): 2 / 10 rows, then 0.4 / 11 rows.
  ASSERT_EQ(c.late_error.size(), 2u);
  EXPECT_NEAR(c.late_error[0], 0.2, 1e-12);
  EXPECT_NEAR(c.late_error[1], 0.4 / 11, 1e-12);
  // The input jumps by 1 between each of the 20 steps' inputs: 19 changes.
  ASSERT_EQ(m.input_total_variation.size(), 1u);
  EXPECT_NEAR(m.input_total_variation[0], 19.0, 1e-12);
  EXPECT_NEAR(m.status_share.at("converged"), 1.0, 1e-12);
}

// A run from another initial state than the scenario's (RunOptions::x0): the first segment's
// step is the run's, -0.5 -> 0 (band 0.01), not the registered x0's -1 -> 0 (band 0.02).
TEST(ScenarioMetrics, FirstStepIsTakenFromTheRunsInitialState) {
  Scenario sc = find_scenario("msd-servo");
  sc.duration = 2.0;
  sc.reference = {{0.0, vec2(0.0, 0.0)}};
  sc.x0 = vec2(-1.0, 0.0);
  // x(t): -0.5 until 0.4 s, then 0.015 above the reference until 1.0 s, then 0.
  std::vector<TrajectoryRow> rows;
  for (int k = 0; k <= 10; ++k) {
    TrajectoryRow row;
    row.t = 0.2 * k;
    row.x = vec2(row.t < 0.4 - 1e-9 ? -0.5 : (row.t < 1.0 - 1e-9 ? 0.015 : 0.0), 0.0);
    row.reference = sc.reference_at(row.t);
    row.input = Eigen::VectorXd::Zero(1);
    row.status = "converged";
    rows.push_back(row);
  }
  const CoordinateMetrics c = compute_metrics(sc, rows).coordinates.at(0);
  EXPECT_NEAR(c.settling_time.at(0), 1.0, 1e-12);  // 0.4 s with the registered x0's band
  EXPECT_NEAR(c.overshoot.at(0), 0.015 / 0.5, 1e-12);
}

TEST(FrozenLoopAnalysis, MatchesBruteForceAndRouthHurwitz) {
  const double M = 1.0, D = 0.5, K = 1.0;
  for (const auto& g : {std::array<double, 3>{1.2, 1.0, 1.2}, std::array<double, 3>{0.5, 2.0, 0.1},
                        std::array<double, 3>{3.0, 0.0, 1.0}, std::array<double, 3>{1.0, -0.1, 1.0}}) {
    const FrozenLoop f = analyse_frozen_loop(g[0], g[1], g[2], M, D, K);
    // Brute force on a finer grid.
    double distance = 1e300;
    for (int i = 0; i < 200000; ++i) {
      const double w = std::pow(10.0, -3.0 + 6.0 * i / 199999.0);
      const std::complex<double> s(0.0, w);
      const std::complex<double> l = (g[0] + g[1] / s + g[2] * s) / (M * s * s + D * s + K);
      distance = std::min(distance, std::abs(1.0 + l));
    }
    const bool stable = g[1] > 0 ? (D + g[2]) * (K + g[0]) > M * g[1] : g[1] == 0.0;
    EXPECT_NEAR(std::fabs(f.stability_margin), distance, 1e-4 * distance + 1e-9);
    EXPECT_EQ(f.stability_margin > 0, stable) << g[0] << " " << g[1] << " " << g[2];
  }
  // The paper's fixed MSD gains: |L| = 1 where the crossover says.
  const FrozenLoop fixed = analyse_frozen_loop(1.2, 1.0, 1.2, M, D, K);
  const std::complex<double> s(0.0, fixed.crossover_rad_s);
  EXPECT_NEAR(std::abs((1.2 + 1.0 / s + 1.2 * s) / (s * s + 0.5 * s + 1.0)), 1.0, 1e-9);
}

TEST(ScenarioRunner, CsvHasTheDocumentedColumnsAndOneRowPerStep) {
  RunOptions options;
  options.controller = "adaptive";
  options.deterministic = true;
  options.max_iterations = 3;
  const RunResult result = run_scenario(find_scenario("manipulator-servo"), options);
  const std::string dir = std::string(PINNPID_BINARY_DIR) + "/scenario_test";
  std::filesystem::create_directories(dir);
  write_trajectory_csv(result, dir + "/trajectory.csv");
  const std::string csv = read_file(dir + "/trajectory.csv");
  const std::string header = csv.substr(0, csv.find('\n'));
  EXPECT_EQ(header,
            "t,x0,x1,x2,x3,ref0,ref1,ref2,ref3,u0,u1,gain0,gain1,gain2,gain3,gain4,gain5,cost,iterations,compute_us,status");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + 200 + 1);
  EXPECT_EQ(result.rows.size(), 201u);
  EXPECT_NEAR(result.rows.back().t, 40.0, 1e-9);
  for (std::size_t k = 0; k + 1 < result.rows.size(); ++k) {
    ASSERT_TRUE(result.rows[k].input.allFinite());
    EXPECT_EQ(result.rows[k].iterations, 3);
    EXPECT_EQ(result.rows[k].compute_us, 0.0);
  }
  const std::string json = metrics_json(result);
  EXPECT_NE(json.find("\"scenario\": \"manipulator-servo\""), std::string::npos);
  EXPECT_NE(json.find("\"settling_time_s\""), std::string::npos);
}

TEST(ScenarioRunner, DeterministicRunsAreBitIdentical) {
  RunOptions options;
  options.controller = "adaptive";
  options.deterministic = true;
  options.max_iterations = 5;
  options.seed = 7;  // msd-servo has sensor noise
  const std::string dir = std::string(PINNPID_BINARY_DIR) + "/scenario_test";
  std::filesystem::create_directories(dir);
  for (int run = 0; run < 2; ++run) {
    const RunResult result = run_scenario(find_scenario("msd-servo"), options);
    write_trajectory_csv(result, dir + "/determinism_" + std::to_string(run) + ".csv");
  }
  const std::string first = read_file(dir + "/determinism_0.csv");
  EXPECT_GT(first.size(), 10000u);
  EXPECT_EQ(first, read_file(dir + "/determinism_1.csv"));
  options.seed = 8;
  write_trajectory_csv(run_scenario(find_scenario("msd-servo"), options), dir + "/determinism_2.csv");
  EXPECT_NE(first, read_file(dir + "/determinism_2.csv"));  // the seed reaches the noise
}

TEST(ScenarioRunner, UnknownNamesAreRejectedWithTheKnownOnes) {
  try {
    find_scenario("msd");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("msd-servo-stable"), std::string::npos);
  }
  RunOptions options;
  options.controller = "lqr";
  EXPECT_THROW(run_scenario(find_scenario("msd-servo"), options), std::invalid_argument);
}

// scalar = "float" runs the PID controller in float. With frozen gains (the paper's fixed PID on
// msd-servo, its 3 % noise the same seed) the law is the double one in float arithmetic: each
// input is within a few float roundings of the double law's (|u| <= 1 here, so 1e-6 is ~8 float
// epsilons of the box), and the stable loop damps, not amplifies, what one step's rounding moves
// the state. The adaptive controller's iterates are not compared (a rounding flips Adam's
// sign-normalised steps near an optimum); its float run must keep its inputs finite and inside
// the box, and report the scalar it ran.
TEST(ScenarioRunner, FloatControllerIsTheDoubleLawToFloatRounding) {
  const Scenario& sc = find_scenario("msd-servo");
  RunOptions options;
  options.controller = "fixed";
  const RunResult in_double = run_scenario(sc, options);
  options.scalar = "float";
  const RunResult in_float = run_scenario(sc, options);
  ASSERT_EQ(in_double.rows.size(), in_float.rows.size());
  double largest = 0.0, difference = 0.0;
  for (std::size_t k = 0; k + 1 < in_double.rows.size(); ++k) {
    largest = std::max(largest, in_double.rows[k].input.cwiseAbs().maxCoeff());
    difference = std::max(difference, (in_float.rows[k].input - in_double.rows[k].input).cwiseAbs().maxCoeff());
  }
  EXPECT_GT(largest, 0.1);  // the law acted
  EXPECT_GT(difference, 0.0);  // float arithmetic did run
  EXPECT_LT(difference, 1e-6 * (sc.input_upper - sc.input_lower).maxCoeff()) << "largest input " << largest;

  options.controller = "adaptive";
  options.deterministic = true;
  options.max_iterations = 20;
  const RunResult adaptive = run_scenario(sc, options);
  for (std::size_t k = 0; k + 1 < adaptive.rows.size(); ++k) {
    const Eigen::VectorXd& u = adaptive.rows[k].input;
    ASSERT_TRUE(u.allFinite()) << "step " << k;
    EXPECT_TRUE((u.array() >= sc.input_lower.array()).all() && (u.array() <= sc.input_upper.array()).all()) << "step " << k;
    EXPECT_TRUE(adaptive.rows[k].iterations >= 1 && adaptive.rows[k].iterations <= 20) << "step " << k;
  }
  EXPECT_EQ(adaptive.settings.at("scalar"), "float");
}

// The float controller is compiled for the plant's committed architecture only. A weight file of
// another one (here the committed msd model with one more neuron in its first hidden layer, its
// weights 0: the same function, so its test vector still holds) runs in double, on the
// runtime-sized network, and float refuses it naming the plant and the file.
TEST(ScenarioRunner, FloatRefusesAnotherArchitectureWhichDoubleRuns) {
  pinnpid::MlpWeights w = pinnpid::read_weight_file(std::string(PINNPID_SOURCE_DIR) + "/models/msd.pinn");
  const auto inputs = static_cast<std::size_t>(w.layer_sizes[0]);
  const auto hidden = static_cast<std::size_t>(w.layer_sizes[1]);
  w.weights[0].insert(w.weights[0].end(), inputs, 0.0);
  w.biases[0].push_back(0.0);
  std::vector<double> next;
  for (std::size_t row = 0; row < static_cast<std::size_t>(w.layer_sizes[2]); ++row) {
    next.insert(next.end(), w.weights[1].begin() + static_cast<std::ptrdiff_t>(row * hidden),
                w.weights[1].begin() + static_cast<std::ptrdiff_t>((row + 1) * hidden));
    next.push_back(0.0);
  }
  w.weights[1] = next;
  ++w.layer_sizes[1];
  const std::string dir = std::string(PINNPID_BINARY_DIR) + "/scenario_test";
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/msd-one-neuron-wider.pinn";
  pinnpid::write_weight_file(path, w);

  const Scenario& sc = find_scenario("msd-servo");
  RunOptions options;
  options.model_path = path;
  options.deterministic = true;
  options.max_iterations = 5;
  const RunResult in_double = run_scenario(sc, options);
  ASSERT_GT(in_double.rows.size(), 1u);
  for (std::size_t k = 0; k + 1 < in_double.rows.size(); ++k) ASSERT_TRUE(in_double.rows[k].input.allFinite()) << k;
  options.scalar = "float";
  try {
    run_scenario(sc, options);
    FAIL() << "float ran a model of another architecture";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("scalar float needs the architecture of plant msd's committed model; " + path),
              std::string::npos)
        << e.what();
  }
}

TEST(ScenarioRunner, UnknownScalarAndBiasRestartAreRejectedWithTheKnownOnes) {
  RunOptions options;
  options.scalar = "half";
  try {
    run_scenario(find_scenario("msd-servo"), options);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("unknown scalar 'half' (double, float)"), std::string::npos) << e.what();
  }
  options.scalar = "double";
  options.estimator_bias_restart = "always";
  try {
    run_scenario(find_scenario("msd-servo"), options);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("unknown bias restart 'always' (none, mean, estimate, both)"), std::string::npos)
        << e.what();
  }
}

}  // namespace
