// Every built-in plant's registration is consistent with its model class, its committed model
// and its scenarios, and dispatch by name finds exactly the registered plants.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "builtin_plants.hpp"
#include "pinnpid/pinn_model.hpp"
#include "pinnpid/plants/named_parameters.hpp"
#include "pinnpid/weight_file.hpp"

namespace {

using namespace pinnpid;
using namespace pinnpid::scenarios;

// Whether gains [Kp..., Ki..., Kd...] are one (Kp, Ki, Kd) of the grid on every one of m inputs.
bool on_grid(const FixedPidGrid& grid, const Eigen::VectorXd& gains, int m) {
  const auto has = [](const std::vector<double>& values, double v) {
    return std::find(values.begin(), values.end(), v) != values.end();
  };
  if (gains.size() != 3 * m) return false;
  for (int i = 0; i < m; ++i) {
    if (gains(i) != gains(0) || gains(m + i) != gains(m) || gains(2 * m + i) != gains(2 * m)) return false;
  }
  return has(grid.kp, gains(0)) && has(grid.ki, gains(m)) && has(grid.kd, gains(2 * m));
}

template <class Registration>
void check_registration() {
  using Plant = typename Registration::Plant;
  constexpr int n = Plant::kStateSize, m = Plant::kInputSize;
  const std::string name = Plant::name();
  SCOPED_TRACE(name);
  EXPECT_EQ(Registration::state_names().size(), std::size_t{n});
  EXPECT_EQ(Registration::input_names().size(), std::size_t{m});
  ASSERT_EQ(Registration::controlled().size(), std::size_t{m});
  for (int c : Registration::controlled()) EXPECT_TRUE(c >= 0 && c < n) << c;
  // AdaptivePid's per-coordinate PID drives state coordinate i with input i
  // (GainStructure::kPerCoordinate), and the runner passes controlled() to the metrics only: a
  // registration whose input i acts on another coordinate must order its state so.
  for (int i = 0; i < m; ++i) {
    EXPECT_EQ(Registration::controlled()[static_cast<std::size_t>(i)], i)
        << Registration::Plant::name() << ": input " << i << " must act on state coordinate " << i;
  }
  EXPECT_EQ(Registration::gain_names().size(), std::size_t{3 * m});

  // The committed model is the registered architecture, interval and plant.
  const std::string path = std::string(PINNPID_SOURCE_DIR) + "/models/" + name + ".pinn";
  const MlpWeights weights = read_weight_file(path);
  EXPECT_EQ(weights.plant, name);
  EXPECT_EQ(weights.dt, Registration::kDt);
  EXPECT_EQ(weights.layer_sizes, FixedNet<Registration>::layer_sizes());
  EXPECT_NO_THROW(PinnModel<FixedNet<Registration>>::from_weights(weights));

  // The payload variant: the nominal plant at factor 1, another one above.
  EXPECT_EQ(named_values(Registration::with_payload(1.0).params()), named_values(Plant().params()));
  EXPECT_NE(named_values(Registration::with_payload(1.2).params()), named_values(Plant().params()));

  const auto input_box = Plant::input_box();
  using Constraint = std::decay_t<decltype(Registration::stability_constraint())>;
  const auto scenarios = Registration::scenarios();
  const FixedPidGrid grid = Registration::fixed_pid_grid();
  EXPECT_FALSE(scenarios.empty());
  for (const Scenario& s : scenarios) {
    SCOPED_TRACE(s.name);
    EXPECT_EQ(s.plant, name);
    EXPECT_EQ(s.dt, Registration::kDt);
    EXPECT_EQ(s.name.rfind(name + "-", 0), 0u) << "a scenario's name starts with its plant's";
    EXPECT_EQ(s.state_size(), n);
    EXPECT_EQ(s.input_size(), m);
    EXPECT_EQ(s.state_weight.size(), n);
    EXPECT_EQ(s.input_weight.size(), m);
    EXPECT_EQ(s.input_upper.size(), m);
    EXPECT_EQ(s.controlled, Registration::controlled());
    EXPECT_EQ(s.gain_names, Registration::gain_names());
    EXPECT_EQ(s.gain_lower.size(), 3 * m);
    EXPECT_EQ(s.gain_upper.size(), 3 * m);
    EXPECT_EQ(s.fixed_gains.size(), 3 * m);
    EXPECT_TRUE(s.tuned_gains.size() == 0 || s.tuned_gains.size() == 3 * m);
    for (int i = 0; i < m; ++i) {
      // The actuator box lies inside the box the model was trained on.
      EXPECT_GE(s.input_lower(i), input_box.lower(i));
      EXPECT_LE(s.input_upper(i), input_box.upper(i));
      EXPECT_LT(s.input_lower(i), s.input_upper(i));
    }
    ASSERT_FALSE(s.reference.empty());
    EXPECT_EQ(s.reference.front().time, 0.0);
    for (const ReferenceStep& step : s.reference) EXPECT_EQ(step.target.size(), n);
    EXPECT_TRUE(!s.stability_constraint || Constraint::kActive) << "a -stable scenario needs a plant constraint";
    // Tuned gains name the scenario of this plant they were tuned on, and lie on the grid.
    EXPECT_EQ(s.tuned_gains.size() > 0, !s.tuned_on.empty());
    if (!s.tuned_on.empty()) {
      EXPECT_TRUE(std::any_of(scenarios.begin(), scenarios.end(), [&](const Scenario& o) { return o.name == s.tuned_on; }))
          << s.tuned_on;
      EXPECT_TRUE(on_grid(grid, s.tuned_gains, m)) << s.tuned_gains.transpose();
    }
    const auto state_box = Plant::state_box();
    for (const Eigen::VectorXd& x0 : s.bar_initial_states) {
      ASSERT_EQ(x0.size(), n);
      for (int i = 0; i < n; ++i) EXPECT_TRUE(x0(i) >= state_box.lower(i) && x0(i) <= state_box.upper(i)) << x0.transpose();
    }
  }
  // The paper's fixed gains lie on the tuning grid (the grid-tuned PID is at least as good).
  EXPECT_TRUE(on_grid(grid, scenarios.front().fixed_gains, m)) << scenarios.front().fixed_gains.transpose();
  // The validation trajectory starts in the state box and stays in the input box.
  const ValidationTrajectory validation = Registration::validation_trajectory();
  EXPECT_FALSE(validation.name.empty());
  ASSERT_EQ(validation.x0.size(), n);
  ASSERT_EQ(validation.inputs.cols(), m);
  EXPECT_GT(validation.inputs.rows(), 0);
  const auto state_box = Plant::state_box();
  for (int i = 0; i < n; ++i) EXPECT_TRUE(validation.x0(i) >= state_box.lower(i) && validation.x0(i) <= state_box.upper(i));
  for (Eigen::Index k = 0; k < validation.inputs.rows(); ++k) {
    for (int i = 0; i < m; ++i) {
      EXPECT_TRUE(validation.inputs(k, i) >= input_box.lower(i) && validation.inputs(k, i) <= input_box.upper(i));
    }
  }
  // The frozen-loop analysis applies only to a scalar plant.
  EXPECT_TRUE(!Registration::second_order() || m == 1);
}

TEST(PlantRegistration, EveryRegistrationFitsItsPlantModelAndScenarios) {
  for_each_plant([](auto registration) { check_registration<decltype(registration)>(); });
}

TEST(PlantRegistration, DispatchByNameFindsEachPlantAndNamesTheKnownOnes) {
  std::set<std::string> names;
  for_each_plant([&names](auto registration) {
    const std::string name = decltype(registration)::Plant::name();
    EXPECT_TRUE(names.insert(name).second) << "two plants named " << name;
    EXPECT_EQ(with_plant(name, [](auto found) { return std::string(decltype(found)::Plant::name()); }), name);
  });
  try {
    with_plant("boiler", [](auto) {});
    FAIL() << "an unknown plant must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), "unknown plant 'boiler' (built-in: " + builtin_plant_names() + ")");
    for (const std::string& name : names) EXPECT_NE(builtin_plant_names().find(name), std::string::npos) << name;
  }
  // Every scenario belongs to a registered plant and has a unique name.
  std::set<std::string> scenario_names;
  for (const Scenario& s : all_scenarios()) {
    EXPECT_EQ(names.count(s.plant), 1u) << s.name;
    EXPECT_TRUE(scenario_names.insert(s.name).second) << s.name;
  }
}

}  // namespace
