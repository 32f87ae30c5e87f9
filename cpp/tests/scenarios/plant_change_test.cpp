// The simulated plant apart from the model: RunOptions::plant_parameters (a "real" plant that
// differs from the nominal one) and plant changes during a run (Scenario::plant_changes and
// RunOptions::plant_changes), on the MSD under its fixed PID (no optimiser, so two runs differ
// only where their plants do).
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>

#include "closed_loop.hpp"

namespace {

using namespace pinnpid::scenarios;

RunResult run_fixed(const RunOptions& given) {
  RunOptions options = given;
  options.controller = "fixed";
  return run_scenario(find_scenario("msd-servo"), options);
}

// Largest |x_a - x_b| over the rows with t in [from, to].
double max_state_difference(const RunResult& a, const RunResult& b, double from, double to) {
  double d = 0.0;
  for (std::size_t k = 0; k < a.rows.size(); ++k) {
    if (a.rows[k].t < from - 1e-9 || a.rows[k].t > to + 1e-9) continue;
    d = std::max(d, (a.rows[k].x - b.rows[k].x).cwiseAbs().maxCoeff());
  }
  return d;
}

std::string message_of(const RunOptions& options) {
  try {
    run_fixed(options);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(PlantChange, DefaultValuesByNameChangeNothing) {
  RunOptions by_name;
  by_name.plant_parameters = {{"mass", 1.0}, {"damping", 0.5}, {"stiffness", 1.0}};
  const RunResult a = run_fixed({}), b = run_fixed(by_name);
  // The same computation twice: equal up to nothing but the order of identical operations.
  EXPECT_LE(max_state_difference(a, b, 0.0, 1e9), 1e-12);
  EXPECT_EQ(b.settings.at("plant_parameters"), "mass=1.000000,damping=0.500000,stiffness=1.000000");
}

TEST(PlantChange, AChangeActsFromItsTimeOn) {
  RunOptions changed;
  changed.plant_changes = {parse_plant_change("10:mass=2")};
  const RunResult a = run_fixed({}), b = run_fixed(changed);
  // The state at t = 10 s is the end of the last unchanged interval; the next differs.
  EXPECT_LE(max_state_difference(a, b, 0.0, 10.0), 1e-12);
  const double after = max_state_difference(a, b, 10.0 + 1e-6, 1e9);
  std::printf("msd-servo fixed PID, mass 1 -> 2 at 10 s: max state difference after it %.3g\n", after);
  EXPECT_GT(after, 1e-3);
}

TEST(PlantChange, AChangeAtZeroIsTheRealPlant) {
  RunOptions at_zero, real;
  at_zero.plant_changes = {{0.0, {{"mass", 2.0}}}};
  real.plant_parameters = {{"mass", 2.0}};
  EXPECT_LE(max_state_difference(run_fixed(at_zero), run_fixed(real), 0.0, 1e9), 1e-12);
}

TEST(PlantChange, ChangesAccumulateInTimeOrder) {
  // Given out of order; each applies on top of the ones before it in time.
  RunOptions two, one;
  two.plant_changes = {parse_plant_change("20:damping=1.5"), parse_plant_change("10:mass=2")};
  one.plant_changes = {parse_plant_change("10:mass=2")};
  const RunResult a = run_fixed(one), b = run_fixed(two);
  EXPECT_LE(max_state_difference(a, b, 0.0, 20.0), 1e-12);
  EXPECT_GT(max_state_difference(a, b, 20.0 + 1e-6, 1e9), 1e-3);
}

TEST(PlantChange, BadParametersAreRefusedByName) {
  RunOptions unknown, infinite, late;
  unknown.plant_parameters = {{"mas", 2.0}};
  EXPECT_EQ(message_of(unknown), "plant msd: unknown parameter 'mas' (mass, damping, stiffness)");
  infinite.plant_parameters = {{"mass", INFINITY}};
  EXPECT_EQ(message_of(infinite), "plant msd: parameter 'mass' must be finite");
  late.plant_changes = {{5.0, {{"stiff", 2.0}}}};
  EXPECT_EQ(message_of(late), "plant msd: unknown parameter 'stiff' (mass, damping, stiffness)");
}

TEST(PlantChange, ParsersNameWhatIsWrong) {
  const auto parsed = parse_plant_parameters("mass=1.3,damping=0.25");
  ASSERT_EQ(parsed.size(), 2u);
  EXPECT_EQ(parsed[1].first, "damping");
  EXPECT_EQ(parsed[1].second, 0.25);
  const PlantChange change = parse_plant_change("12.5:mass=2");
  EXPECT_EQ(change.time, 12.5);
  const auto message = [](auto parse, const std::string& text) {
    try {
      parse(text);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  const auto parameters = [](const std::string& t) { return parse_plant_parameters(t); };
  const auto plant_change = [](const std::string& t) { return parse_plant_change(t); };
  EXPECT_EQ(message(parameters, "mass"), "plant parameters 'mass': expected NAME=VALUE[,NAME=VALUE...], got 'mass'");
  EXPECT_EQ(message(parameters, "mass=1,"), "plant parameters 'mass=1,': expected NAME=VALUE[,NAME=VALUE...], got ''");
  EXPECT_EQ(message(parameters, "mass=1x"), "plant parameters 'mass=1x': the value of 'mass' is not a number");
  EXPECT_EQ(message(plant_change, "mass=2"),
            "plant change 'mass=2': expected TIME:NAME=VALUE[,NAME=VALUE...], e.g. 20:mass=1.3");
  EXPECT_EQ(message(plant_change, "soon:mass=2"), "plant change 'soon:mass=2': TIME must be a number");
  EXPECT_EQ(message(plant_change, "-1:mass=2"), "plant change '-1:mass=2': need TIME >= 0");
}

}  // namespace
