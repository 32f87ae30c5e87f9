// Every way a simulation can go wrong surfaces as a SimulationError (or the model's own
// exception), never as a silently wrong state; and the simulator stays usable afterwards.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "pinnpid/plants/mass_spring_damper.hpp"
#include "pinnpid/plants/two_link_manipulator.hpp"
#include "pinnpid/sim/ode_model.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"

namespace {

using pinnpid::OdeModel;
using pinnpid::SimulationError;
using pinnpid::SimulatorSettings;
using pinnpid::ZohSimulator;
using Kind = SimulationError::Kind;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

template <class Call>
SimulationError expect_simulation_error(const Call& call, Kind kind) {
  try {
    call();
  } catch (const SimulationError& error) {
    EXPECT_EQ(static_cast<int>(error.kind()), static_cast<int>(kind)) << error.what();
    return error;
  }
  ADD_FAILURE() << "no SimulationError thrown";
  return SimulationError(Kind::kBadArgument, "none");
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST(SimulatorErrors, BadArgumentsAreRejected) {
  ZohSimulator simulator{pinnpid::TwoLinkManipulator<>()};
  const Eigen::VectorXd x0 = Eigen::Vector4d(0.1, 0.2, 0.0, 0.0);
  const Eigen::VectorXd u = Eigen::Vector2d(0.1, -0.1);
  const std::vector<double> times = {0.1, 0.2};

  auto error = expect_simulation_error(
      [&] { simulator.simulate(Eigen::Vector3d(0, 0, 0), u, times); }, Kind::kBadArgument);
  EXPECT_TRUE(contains(error.what(), "x0 has 3 entries")) << error.what();
  error = expect_simulation_error(
      [&] { simulator.simulate(x0, Eigen::VectorXd::Zero(1), times); }, Kind::kBadArgument);
  EXPECT_TRUE(contains(error.what(), "u has 1 entries")) << error.what();

  Eigen::VectorXd bad_x0 = x0;
  bad_x0(2) = kNaN;
  expect_simulation_error([&] { simulator.simulate(bad_x0, u, times); }, Kind::kBadArgument);
  Eigen::VectorXd bad_u = u;
  bad_u(1) = kInf;
  expect_simulation_error([&] { simulator.advance(x0, bad_u, 0.2); }, Kind::kBadArgument);

  error = expect_simulation_error([&] { simulator.simulate(x0, u, {0.2, 0.1}); },
                                  Kind::kBadArgument);
  EXPECT_TRUE(contains(error.what(), "nondecreasing")) << error.what();
  expect_simulation_error([&] { simulator.simulate(x0, u, {-0.1, 0.1}); }, Kind::kBadArgument);
  expect_simulation_error([&] { simulator.simulate(x0, u, {0.1, kNaN}); }, Kind::kBadArgument);
  expect_simulation_error([&] { simulator.advance(x0, u, -1e-3); }, Kind::kBadArgument);
  expect_simulation_error([&] { simulator.advance(x0, u, kInf); }, Kind::kBadArgument);

  // Still usable afterwards.
  EXPECT_TRUE(simulator.advance(x0, u, 0.2).allFinite());
}

TEST(SimulatorErrors, InvalidSettingsAndModelAreRejected) {
  const pinnpid::MassSpringDamper<> plant;
  const auto make = [&](SimulatorSettings settings) { ZohSimulator simulator(plant, settings); };
  SimulatorSettings s;
  s.rtol = -1e-6;
  expect_simulation_error([&] { make(s); }, Kind::kBadArgument);
  s = {};
  s.rtol = 0.0;
  s.atol = 0.0;
  expect_simulation_error([&] { make(s); }, Kind::kBadArgument);
  s = {};
  s.atol = kNaN;
  expect_simulation_error([&] { make(s); }, Kind::kBadArgument);
  s = {};
  s.max_steps_per_interval = 0;
  expect_simulation_error([&] { make(s); }, Kind::kBadArgument);
  s = {};
  s.max_order = 6;
  expect_simulation_error([&] { make(s); }, Kind::kBadArgument);
  s = {};
  s.max_mode_switches_per_interval = -1;
  expect_simulation_error([&] { make(s); }, Kind::kBadArgument);
  expect_simulation_error([&] { ZohSimulator simulator{std::shared_ptr<const OdeModel>{}}; },
                          Kind::kBadArgument);
}

TEST(SimulatorErrors, ImpossibleToleranceSurfacesCvodeFailure) {
  SimulatorSettings settings;
  settings.rtol = 0.0;
  settings.atol = 1e-300;  // far below what double precision can resolve
  ZohSimulator simulator(pinnpid::TwoLinkManipulator<>(), settings);
  const auto error = expect_simulation_error(
      [&] { simulator.advance(Eigen::Vector4d(1.0, 0.5, 0.2, 0.1), Eigen::Vector2d(0.1, 0.1), 0.2); },
      Kind::kSolverFailure);
  EXPECT_EQ(error.flag_name(), "CV_TOO_MUCH_ACC") << error.what();
  EXPECT_LT(error.flag(), 0);
  EXPECT_TRUE(contains(error.what(), "CV_TOO_MUCH_ACC")) << error.what();
  EXPECT_EQ(error.state().size(), 4);
  std::printf("impossible tolerance: %s\n", error.what());
}

TEST(SimulatorErrors, TinyStepBudgetSurfacesTooMuchWork) {
  SimulatorSettings settings;
  settings.max_steps_per_interval = 5;
  ZohSimulator simulator(pinnpid::TwoLinkManipulator<>(), settings);
  const Eigen::VectorXd x0 = Eigen::Vector4d(1.0, 0.5, 0.2, 0.1);
  const Eigen::VectorXd u = Eigen::Vector2d(0.1, 0.1);
  const auto error = expect_simulation_error([&] { simulator.advance(x0, u, 0.2); },
                                             Kind::kSolverFailure);
  EXPECT_EQ(error.flag_name(), "CV_TOO_MUCH_WORK") << error.what();
  EXPECT_GT(error.time(), 0.0);
  EXPECT_LT(error.time(), 0.2);
  EXPECT_TRUE(error.state().allFinite());
  EXPECT_LE(simulator.last_stats().steps, 5);
  std::printf("tiny step budget: %s\n", error.what());
  // The budget covers the whole call, also across several output times.
  std::vector<double> many_times;
  for (int i = 1; i <= 100; ++i) many_times.push_back(0.002 * i);
  expect_simulation_error([&] { simulator.simulate(x0, u, many_times); }, Kind::kSolverFailure);
  EXPECT_LE(simulator.last_stats().steps, 5);
}

// A model that blows up: its right-hand side turns non-finite beyond x0 = 1.
class BlowingUpModel final : public OdeModel {
 public:
  std::string name() const override { return "blowing-up"; }
  int state_size() const override { return 1; }
  int input_size() const override { return 0; }
  void rhs(int, const ConstVectorRef& x, const ConstVectorRef&, VectorRef xdot) const override {
    xdot(0) = x(0) < 1.0 ? 1.0 : kNaN;
  }
  void state_jacobian(int, const ConstVectorRef&, const ConstVectorRef&,
                      MatrixRef dfdx) const override {
    dfdx.setZero();
  }
};

TEST(SimulatorErrors, NonFiniteRightHandSideSurfaces) {
  ZohSimulator simulator(std::make_shared<BlowingUpModel>());
  const auto error = expect_simulation_error(
      [&] { simulator.advance(Eigen::VectorXd::Zero(1), Eigen::VectorXd(), 2.0); },
      Kind::kSolverFailure);
  EXPECT_TRUE(contains(error.what(), "not finite")) << error.what();
  EXPECT_LT(error.state()(0), 1.0 + 1e-6);
  std::printf("non-finite rhs: %s\n", error.what());
  // Before the blow-up it integrates fine.
  EXPECT_NEAR(simulator.advance(Eigen::VectorXd::Zero(1), Eigen::VectorXd(), 0.5)(0), 0.5, 1e-12);
}

class ThrowingModel final : public OdeModel {
 public:
  std::string name() const override { return "throwing"; }
  int state_size() const override { return 1; }
  int input_size() const override { return 0; }
  void rhs(int, const ConstVectorRef& x, const ConstVectorRef&, VectorRef xdot) const override {
    if (x(0) > 0.5) throw std::domain_error("model left its domain");
    xdot(0) = 1.0;
  }
  void state_jacobian(int, const ConstVectorRef&, const ConstVectorRef&,
                      MatrixRef dfdx) const override {
    dfdx.setZero();
  }
};

TEST(SimulatorErrors, ModelExceptionsPropagateThroughCvode) {
  ZohSimulator simulator(std::make_shared<ThrowingModel>());
  EXPECT_THROW(simulator.advance(Eigen::VectorXd::Zero(1), Eigen::VectorXd(), 1.0),
               std::domain_error);
  EXPECT_NEAR(simulator.advance(Eigen::VectorXd::Zero(1), Eigen::VectorXd(), 0.25)(0), 0.25,
              1e-12);
}

// A bouncing ball with restitution 0.5: infinitely many bounces before t = 1.36 s (Zeno).
class BouncingBall final : public OdeModel {
 public:
  std::string name() const override { return "bouncing ball"; }
  int state_size() const override { return 2; }
  int input_size() const override { return 0; }
  void rhs(int, const ConstVectorRef& x, const ConstVectorRef&, VectorRef xdot) const override {
    xdot(0) = x(1);
    xdot(1) = -9.81;
  }
  void state_jacobian(int, const ConstVectorRef&, const ConstVectorRef&,
                      MatrixRef dfdx) const override {
    dfdx.setZero();
    dfdx(0, 1) = 1.0;
  }
  int switching_function_count() const override { return 1; }
  void switching_functions(int, const ConstVectorRef& x, const ConstVectorRef&,
                           VectorRef values) const override {
    values(0) = x(0);
  }
  void switching_directions(int, IndexVectorRef directions) const override {
    directions(0) = -1;
  }
  int mode_after_switch(int mode, const ConstIndexVectorRef&, const ConstVectorRef&,
                        VectorRef x) const override {
    x(0) = 0.0;
    x(1) = -0.5 * x(1);
    return mode;
  }
};

TEST(SimulatorErrors, ChatteringHybridModelHitsTheSwitchLimit) {
  SimulatorSettings settings;
  settings.max_mode_switches_per_interval = 20;
  ZohSimulator simulator(std::make_shared<BouncingBall>(), settings);
  const Eigen::VectorXd x0 = Eigen::Vector2d(1.0, 0.0);
  const auto error = expect_simulation_error(
      [&] { simulator.advance(x0, Eigen::VectorXd(), 3.0); }, Kind::kTooManyModeSwitches);
  EXPECT_TRUE(contains(error.what(), "mode switches")) << error.what();
  EXPECT_GT(error.time(), 1.0);
  EXPECT_LT(error.time(), 1.36);
  EXPECT_EQ(simulator.last_stats().mode_switches, 21);
  // Up to the fifth bounce (t = 0.4515 * (1 + 2 (0.5 + 0.25 + 0.125 + 0.0625))) it is fine:
  // the first bounce is at sqrt(2 / 9.81) s, every later flight lasts half as long.
  const double first = std::sqrt(2.0 / 9.81);
  const double fifth = first * (1 + 2 * (0.5 + 0.25 + 0.125 + 0.0625));
  const Eigen::VectorXd at_fifth = simulator.advance(x0, Eigen::VectorXd(), fifth + 1e-9);
  EXPECT_EQ(simulator.last_stats().mode_switches, 5);
  EXPECT_NEAR(at_fifth(0), 0.0, 1e-6);
}

// x = [clock, recorded switch time]; one switch when the clock reaches 0.1, which records the
// (CVODE-located) switch time in x(1).
class ClockWithSwitch final : public OdeModel {
 public:
  std::string name() const override { return "clock"; }
  int state_size() const override { return 2; }
  int input_size() const override { return 0; }
  int mode_count() const override { return 2; }
  void rhs(int, const ConstVectorRef&, const ConstVectorRef&, VectorRef xdot) const override {
    xdot(0) = 1.0;
    xdot(1) = 0.0;
  }
  void state_jacobian(int, const ConstVectorRef&, const ConstVectorRef&,
                      MatrixRef dfdx) const override {
    dfdx.setZero();
  }
  int switching_function_count() const override { return 1; }
  void switching_functions(int mode, const ConstVectorRef& x, const ConstVectorRef&,
                           VectorRef values) const override {
    values(0) = mode == 0 ? x(0) - 0.1 : 1.0;
  }
  int mode_after_switch(int, const ConstIndexVectorRef&, const ConstVectorRef&,
                        VectorRef x) const override {
    x(1) = x(0);
    return 1;
  }
};

TEST(SimulatorErrors, OutputTimeWithinRoundingOfASwitchIsNotAnError) {
  ZohSimulator simulator(std::make_shared<ClockWithSwitch>());
  const Eigen::VectorXd x0 = Eigen::Vector2d(0.0, -1.0);
  const double switch_time = simulator.advance(x0, Eigen::VectorXd(), 0.3)(1);
  ASSERT_NEAR(switch_time, 0.1, 1e-12);
  // Output times one and two ulps after the switch CVODE will locate again.
  const double one_ulp = std::nextafter(switch_time, 1.0);
  const double two_ulps = std::nextafter(one_ulp, 1.0);
  const Eigen::MatrixXd states = simulator.simulate(x0, Eigen::VectorXd(), {one_ulp, two_ulps, 0.2});
  EXPECT_EQ(simulator.last_stats().mode_switches, 1);
  // The root search now ends at one_ulp, so CVODE locates the switch within rounding of it.
  std::printf("switch at %.17g, output at %.17g (%+g ulps)\n", states(0, 1), one_ulp,
              (one_ulp - states(0, 1)) / (two_ulps - one_ulp));
  EXPECT_LE(states(0, 1), one_ulp);
  EXPECT_NEAR(states(0, 1), switch_time, 1e-12);
  EXPECT_NEAR(states(0, 0), one_ulp, 1e-15);
  EXPECT_NEAR(states(2, 0), 0.2, 1e-12);
}

TEST(SimulatorErrors, SwitchLimitAppliesToThePlantHybrid) {
  SimulatorSettings settings;
  settings.max_mode_switches_per_interval = 0;
  ZohSimulator simulator(pinnpid::TwoLinkManipulator<>(), settings);
  // dbeta reverses inside the interval: one switch is needed, none allowed.
  const auto error = expect_simulation_error(
      [&] {
        simulator.advance(Eigen::Vector4d(0.5, 0.0, 0.0, 0.3), Eigen::Vector2d(0.0, -0.3), 0.2);
      },
      Kind::kTooManyModeSwitches);
  EXPECT_TRUE(contains(error.what(), "slip+")) << error.what();
}

}  // namespace
