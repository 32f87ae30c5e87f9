#include "scenario.hpp"

#include <cmath>
#include <stdexcept>

namespace pinnpid::scenarios {

int Scenario::steps() const { return static_cast<int>(std::lround(duration / dt)); }

Eigen::VectorXd Scenario::reference_at(double t) const {
  // Half a step of tolerance: t = k dt computed in floating point must hit the step at k dt.
  Eigen::VectorXd r = reference.front().target;
  for (const ReferenceStep& step : reference) {
    if (t + 0.5 * dt * 1e-6 >= step.time) r = step.target;
  }
  return r;
}

Eigen::MatrixXd Scenario::reference_window(double t, int window_horizon) const {
  Eigen::MatrixXd window(state_size(), window_horizon + 1);
  for (int j = 0; j <= window_horizon; ++j) window.col(j) = reference_at(t + j * dt);
  return window;
}

namespace {

Eigen::VectorXd vec(std::initializer_list<double> values) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(values.size()));
  Eigen::Index i = 0;
  for (double value : values) v(i++) = value;
  return v;
}

Scenario manipulator_base() {
  Scenario s;
  s.plant = PlantKind::kManipulator;
  s.dt = 0.2;
  s.duration = 40.0;
  s.x0 = vec({-2.0, 1.5, 0.0, 0.0});
  s.controlled = {0, 1};
  s.state_weight = vec({100.0, 100.0, 0.01, 0.01});
  s.input_weight = vec({0.01, 0.01});
  s.input_lower = vec({-0.48, -0.48});
  s.input_upper = vec({0.48, 0.48});
  s.gain_lower = vec({0, 0, -3, -3, 0, 0});
  s.gain_upper = vec({3, 3, 3, 3, 3, 3});
  s.gain_names = {"Kp_a", "Kp_b", "Ki_a", "Ki_b", "Kd_a", "Kd_b"};
  s.horizon = 20;
  s.max_iterations = 16000;
  s.fixed_gains = vec({2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
  return s;
}

Scenario msd_base() {
  Scenario s;
  s.plant = PlantKind::kMsd;
  s.dt = 0.2;
  s.duration = 60.0;
  s.x0 = vec({-0.7, 0.0});
  s.controlled = {0};
  s.reference = {{0.0, vec({0.0, 0.0})}, {20.0, vec({0.3, 0.0})}, {40.0, vec({-0.5, 0.0})}};
  s.state_weight = vec({1000.0, 1.0});
  s.input_weight = vec({0.01});
  s.input_lower = vec({-1.0});
  s.input_upper = vec({1.0});
  s.gain_lower = vec({0, 0, 0});
  s.gain_upper = vec({5, 5, 5});
  s.gain_names = {"Kp", "Ki", "Kd"};
  s.horizon = 20;
  s.max_iterations = 20000;
  s.fixed_gains = vec({1.2, 1.0, 1.2});
  // tools/tune_fixed_pid.py on msd-servo: IAE 2.164, 0.779 x the paper's fixed PID.
  s.tuned_gains = vec({3.0, 2.0, 2.0});
  s.noise = 0.03;
  return s;
}

std::vector<Scenario> make_scenarios() {
  std::vector<Scenario> all;
  {
    Scenario s = manipulator_base();
    s.name = "manipulator-regulation";
    s.description = "2-DOF manipulator from [-2, 1.5, 0, 0] to the upright equilibrium, 40 s";
    s.reference = {{0.0, vec({0, 0, 0, 0})}};
    // tools/tune_fixed_pid.py: IAE 6.183, 0.963 x the paper's fixed PID (no integral action).
    s.tuned_gains = vec({3.0, 3.0, 0.0, 0.0, 0.2, 0.2});
    all.push_back(s);
  }
  {
    Scenario s = manipulator_base();
    s.name = "manipulator-servo";
    s.description = "2-DOF manipulator, alpha steps 1, -1, 0.5, 0 rad at 8, 16, 24, 32 s (beta 0), from [-2, 1.5, 0, 0]";
    s.reference = {{0.0, vec({0, 0, 0, 0})},  {8.0, vec({1, 0, 0, 0})},    {16.0, vec({-1, 0, 0, 0})},
                   {24.0, vec({0.5, 0, 0, 0})}, {32.0, vec({0, 0, 0, 0})}};
    // tools/tune_fixed_pid.py: IAE 14.54, 0.906 x the paper's fixed PID.
    s.tuned_gains = vec({3.0, 3.0, 0.8, 0.8, 0.0, 0.0});
    all.push_back(s);
  }
  {
    Scenario s = msd_base();
    s.name = "msd-servo";
    s.description = "MSD from [-0.7, 0], z_ref 0 / 0.3 / -0.5 at 0 / 20 / 40 s, 3 % multiplicative sensor noise, 60 s";
    all.push_back(s);
  }
  {
    Scenario s = msd_base();
    s.name = "msd-servo-stable";
    s.description = "msd-servo with the Routh-Hurwitz log barrier on the gains";
    s.stability_constraint = true;
    all.push_back(s);
  }
  {
    Scenario s = msd_base();
    s.name = "msd-frozen-disturbance";
    s.description = "msd-servo, gains frozen at their 25 s values and load disturbance d = 0.3 on u from 25 s";
    s.freeze_time = 25.0;
    s.disturbance = 0.3;
    all.push_back(s);
  }
  {
    Scenario s = msd_base();
    s.name = "msd-frozen-disturbance-stable";
    s.description = "msd-frozen-disturbance with the Routh-Hurwitz log barrier on the gains";
    s.stability_constraint = true;
    s.freeze_time = 25.0;
    s.disturbance = 0.3;
    all.push_back(s);
  }
  return all;
}

}  // namespace

const std::vector<Scenario>& all_scenarios() {
  static const std::vector<Scenario> scenarios = make_scenarios();
  return scenarios;
}

const Scenario& find_scenario(const std::string& name) {
  std::string names;
  for (const Scenario& s : all_scenarios()) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  throw std::invalid_argument("unknown scenario '" + name + "' (known: " + names + ")");
}

}  // namespace pinnpid::scenarios
