// CVODE manipulator (with the stick/slip treatment of the Coulomb term) against NKFB22's labels
// in ../shared/peer-data/nkfb22/data.npz. The labels are scipy RK45 at rtol 1e-3 / atol 1e-6,
// which is only accurate to ~1e-3 (REFERENCE.md section 4), hence the 1.5e-3 bound.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "pinnpid/plants/two_link_manipulator.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"
#include "support/npz_reader.hpp"
#include "support/regularized_coulomb_manipulator.hpp"
#include "support/scipy_rk45.hpp"

namespace {

using pinnpid::TwoLinkManipulator;
using pinnpid::ZohSimulator;
using pinnpid::test_support::NpyArray;

constexpr double kLabelTolerance = 1.5e-3;

std::string data_path() { return std::string(PINNPID_SHARED_DIR) + "/peer-data/nkfb22/data.npz"; }

class Nkfb22Data : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (std::ifstream(data_path()).good()) {
      arrays_ = std::make_unique<std::map<std::string, NpyArray>>(
          pinnpid::test_support::read_npz(data_path()));
    }
  }
  static void TearDownTestSuite() { arrays_.reset(); }

  void SetUp() override {
    if (!arrays_) {
      GTEST_SKIP() << "NKFB22 data not found at " << data_path()
                   << " (set -DPINNPID_SHARED_DIR=<folder holding peer-data/>)";
    }
  }

  static const NpyArray& array(const std::string& name) {
    const auto it = arrays_->find(name);
    if (it == arrays_->end()) throw std::runtime_error("data.npz has no member " + name);
    return it->second;
  }

  static std::unique_ptr<std::map<std::string, NpyArray>> arrays_;
  // The held input the RK45 right-hand-side lambdas read.
  static Eigen::Vector2d current_input_;
};

std::unique_ptr<std::map<std::string, NpyArray>> Nkfb22Data::arrays_;
Eigen::Vector2d Nkfb22Data::current_input_ = Eigen::Vector2d::Zero();

TEST_F(Nkfb22Data, ArchiveHasTheDocumentedLayout) {
  const NpyArray& x = array("X");
  const NpyArray& y = array("Y");
  ASSERT_EQ(x.shape, (std::vector<std::size_t>{20480, 7}));
  ASSERT_EQ(y.shape, (std::vector<std::size_t>{20480, 4}));
  ASSERT_EQ(array("X_test").shape, (std::vector<std::size_t>{800, 7}));
  ASSERT_EQ(array("Y_test").shape, (std::vector<std::size_t>{800, 4}));
  const NpyArray& x0 = array("X0");
  const NpyArray& inputs = array("U");
  const NpyArray& times = array("T");
  ASSERT_EQ(times.shape, (std::vector<std::size_t>{5}));
  // X0 outermost, then U, then T innermost; this also proves the Fortran-order decoding.
  for (std::size_t row = 0; row < 20480; ++row) {
    const std::size_t state = row / 80, input = (row / 5) % 16, time = row % 5;
    ASSERT_EQ(x(row, 0), times[time]) << row;
    for (int j = 0; j < 4; ++j) ASSERT_EQ(x(row, 1 + j), x0(state, j)) << row;
    for (int j = 0; j < 2; ++j) ASSERT_EQ(x(row, 5 + j), inputs(input, j)) << row;
    if (time == 0) {
      for (int j = 0; j < 4; ++j) ASSERT_EQ(y(row, j), x0(state, j)) << row;
    }
  }
  EXPECT_EQ(array("lb")[0], 0.0);
  EXPECT_EQ(array("ub")[0], 0.25);
}

// The test trajectory, regenerated with the simulator from x0 = 0 (the file's x0 columns are
// only cross-checked), compared with Y_test.
TEST_F(Nkfb22Data, ReproducesTestTrajectoryLabels) {
  const NpyArray& x_test = array("X_test");
  const NpyArray& y_test = array("Y_test");
  ZohSimulator simulator{TwoLinkManipulator<>()};
  std::vector<double> times(40);
  for (int j = 0; j < 40; ++j) times[static_cast<std::size_t>(j)] = 0.005 * (j + 1);

  Eigen::VectorXd x = Eigen::VectorXd::Zero(4);
  double max_error = 0.0, sum_error = 0.0, max_x0_difference = 0.0;
  Eigen::Vector4d max_error_per_component = Eigen::Vector4d::Zero();
  long steps = 0, switches = 0;
  for (int k = 0; k < 20; ++k) {
    const double u1 = 0.5 * std::sin(2 * M_PI * k / 19.0);
    Eigen::VectorXd u(2);
    u << u1, -u1;
    const Eigen::MatrixXd states = simulator.simulate(x, u, times);
    steps += simulator.last_stats().steps;
    switches += simulator.last_stats().mode_switches;
    for (std::size_t j = 0; j < 40; ++j) {
      const std::size_t row = static_cast<std::size_t>(k) * 40 + j;
      ASSERT_NEAR(x_test(row, 0), times[j], 1e-15) << row;
      ASSERT_NEAR(x_test(row, 5), u(0), 1e-15) << row;
      ASSERT_NEAR(x_test(row, 6), u(1), 1e-15) << row;
      for (int c = 0; c < 4; ++c) {
        max_x0_difference = std::max(max_x0_difference, std::abs(x_test(row, 1 + c) - x(c)));
        const double error =
            std::abs(states(static_cast<Eigen::Index>(j), c) - y_test(row, static_cast<std::size_t>(c)));
        max_error = std::max(max_error, error);
        max_error_per_component(c) = std::max(max_error_per_component(c), error);
        sum_error += error;
      }
    }
    x = states.bottomRows<1>().transpose();
  }
  std::printf("NKFB22 Y_test (800 rows): max |CVODE - label| = %.3e (per component %.2e %.2e "
              "%.2e %.2e), mean %.2e; X_test x0 columns vs our chain: max %.2e; %ld steps, %ld "
              "mode switches over the 20 intervals\n",
              max_error, max_error_per_component(0), max_error_per_component(1),
              max_error_per_component(2), max_error_per_component(3), sum_error / 3200.0,
              max_x0_difference, steps, switches);
  EXPECT_LE(max_error, kLabelTolerance);
  EXPECT_LE(max_x0_difference, kLabelTolerance);
}

// NKFB22's labels are scipy RK45 (rtol 1e-3, atol 1e-6) solutions of their model. Running a
// transcription of that integrator on TwoLinkManipulator::f must therefore reproduce every label
// to rounding: model identity, checked far below the labels' own integration error.
TEST_F(Nkfb22Data, LabelsAreScipyRk45SolutionsOfThisModel) {
  const TwoLinkManipulator<> plant;
  const auto rhs = [&plant](double, const Eigen::VectorXd& x) -> Eigen::VectorXd {
    return plant.f(x, current_input_);
  };
  const NpyArray& x = array("X");
  const NpyArray& y = array("Y");
  double grid_difference = 0.0;
  for (std::size_t first = 0; first < x.rows(); first += 5) {
    Eigen::VectorXd x0(4);
    for (std::size_t j = 0; j < 4; ++j) x0(static_cast<Eigen::Index>(j)) = x(first, 1 + j);
    current_input_ = Eigen::Vector2d(x(first, 5), x(first, 6));
    std::vector<double> times(5);
    for (std::size_t i = 0; i < 5; ++i) times[i] = x(first + i, 0);
    const auto solution = pinnpid::test_support::scipy_rk45(rhs, x0, times.back(), times);
    for (std::size_t i = 0; i < 5; ++i) {
      for (std::size_t c = 0; c < 4; ++c) {
        grid_difference = std::max(
            grid_difference,
            std::abs(solution.states(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(c)) -
                     y(first + i, c)));
      }
    }
  }
  const NpyArray& x_test = array("X_test");
  const NpyArray& y_test = array("Y_test");
  double test_difference = 0.0;
  Eigen::VectorXd state = Eigen::VectorXd::Zero(4);
  for (std::size_t k = 0; k < 20; ++k) {
    current_input_ = Eigen::Vector2d(x_test(40 * k, 5), x_test(40 * k, 6));
    std::vector<double> times(40);
    for (std::size_t j = 0; j < 40; ++j) times[j] = x_test(40 * k + j, 0);
    const auto solution = pinnpid::test_support::scipy_rk45(rhs, state, times.back(), times);
    for (std::size_t j = 0; j < 40; ++j) {
      for (std::size_t c = 0; c < 4; ++c) {
        test_difference = std::max(
            test_difference,
            std::abs(solution.states(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(c)) -
                     y_test(40 * k + j, c)));
      }
    }
    state = solution.states.bottomRows<1>().transpose();
  }
  std::printf("RK45 (rtol 1e-3, atol 1e-6) transcription on TwoLinkManipulator::f vs the labels: "
              "max difference %.2e on X/Y, %.2e on Y_test\n",
              grid_difference, test_difference);
  EXPECT_LE(grid_difference, 1e-9);
  EXPECT_LE(test_difference, 1e-9);
}

// The full validation grid: 256 initial states x 16 inputs, simulated once per (x0, u) group at
// its 5 times.
//
// The issue asks for <= 1.5e-3 against the X/Y labels. That is not attainable by an accurate
// solution: at rtol 1e-3 RK45 resolves the fast, friction-dominated transient of many groups
// poorly (scipy RK45 at rtol 1e-10 differs from the labels by 5.8e-2 at t = 0.0625 s in row 4126,
// and ~38 % of the groups exceed 1.5e-3), while the test above shows the labels are exactly RK45
// at rtol 1e-3 of this model. So this test checks CVODE against an accurate solution of the same
// model -- CVODE on the tanh(dbeta / 1e-7)-regularised Coulomb term, which needs no switching
// logic (a brute-force tight RK45 on sign(dbeta) stalls in the groups where joint 2 sticks) --
// and reports, without asserting, the distance to the labels.
TEST_F(Nkfb22Data, ReproducesValidationGridAccurately) {
  const NpyArray& x = array("X");
  const NpyArray& y = array("Y");
  ZohSimulator simulator{TwoLinkManipulator<>()};
  ZohSimulator regularized(
      std::make_shared<pinnpid::test_support::RegularizedCoulombManipulator>(1e-7));
  const std::size_t groups = x.rows() / 5;
  double max_error = 0.0, max_label_error = 0.0, sum_label_error = 0.0;
  double max_reference_label_error = 0.0;
  std::size_t worst_row = 0, worst_label_row = 0, rows_within_label_tolerance = 0;
  long steps = 0, switches = 0, max_switches = 0, groups_with_switches = 0;
  long reference_steps = 0;
  double seconds = 0.0;
  for (std::size_t group = 0; group < groups; ++group) {
    const std::size_t first = group * 5;
    Eigen::VectorXd x0(4), u(2);
    for (int j = 0; j < 4; ++j) x0(j) = x(first, 1 + static_cast<std::size_t>(j));
    for (int j = 0; j < 2; ++j) u(j) = x(first, 5 + static_cast<std::size_t>(j));
    std::vector<double> times(5);
    for (std::size_t i = 0; i < 5; ++i) {
      times[i] = x(first + i, 0);
      for (int j = 0; j < 4; ++j) ASSERT_EQ(x(first + i, 1 + static_cast<std::size_t>(j)), x0(j));
      for (int j = 0; j < 2; ++j) ASSERT_EQ(x(first + i, 5 + static_cast<std::size_t>(j)), u(j));
    }
    const auto start = std::chrono::steady_clock::now();
    const Eigen::MatrixXd states = simulator.simulate(x0, u, times);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const auto& stats = simulator.last_stats();
    steps += stats.steps;
    switches += stats.mode_switches;
    max_switches = std::max(max_switches, stats.mode_switches);
    groups_with_switches += stats.mode_switches > 0 ? 1 : 0;

    const Eigen::MatrixXd reference = regularized.simulate(x0, u, times);
    reference_steps += regularized.last_stats().steps;
    for (std::size_t i = 0; i < 5; ++i) {
      double row_label_error = 0.0;
      for (std::size_t c = 0; c < 4; ++c) {
        const auto r = static_cast<Eigen::Index>(i);
        const auto col = static_cast<Eigen::Index>(c);
        const double error = std::abs(states(r, col) - reference(r, col));
        if (error > max_error) {
          max_error = error;
          worst_row = first + i;
        }
        const double label_error = std::abs(states(r, col) - y(first + i, c));
        row_label_error = std::max(row_label_error, label_error);
        sum_label_error += label_error;
        max_reference_label_error =
            std::max(max_reference_label_error, std::abs(reference(r, col) - y(first + i, c)));
      }
      if (row_label_error > max_label_error) {
        max_label_error = row_label_error;
        worst_label_row = first + i;
      }
      rows_within_label_tolerance += row_label_error <= kLabelTolerance ? 1 : 0;
    }
  }
  std::printf("NKFB22 X/Y grid (%zu rows, %zu groups of 0.25 s): max |CVODE - regularised "
              "reference| = %.3e (row %zu); %.1f steps and %.3f mode switches per group (max %ld, "
              "%ld groups switch); %.0f us per 0.25 s group (reference: %.0f steps per group)\n",
              x.rows(), groups, max_error, worst_row,
              static_cast<double>(steps) / static_cast<double>(groups),
              static_cast<double>(switches) / static_cast<double>(groups), max_switches,
              groups_with_switches, 1e6 * seconds / static_cast<double>(groups),
              static_cast<double>(reference_steps) / static_cast<double>(groups));
  std::printf("NKFB22 X/Y labels (not asserted, see above): max |CVODE - label| = %.3e (row %zu), "
              "mean %.2e, %zu of %zu rows within %.1e; max |reference - label| = %.3e\n",
              max_label_error, worst_label_row,
              sum_label_error / (4.0 * static_cast<double>(x.rows())),
              rows_within_label_tolerance, x.rows(), kLabelTolerance, max_reference_label_error);
  EXPECT_LE(max_error, 1e-5);
}

}  // namespace
