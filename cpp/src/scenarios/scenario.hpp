// A closed-loop experiment as data (REFERENCE.md section 2 for the paper's): plant, initial
// state, reference, weights, boxes, the paper's fixed gains, sensor noise, frozen-gain
// disturbance. Each built-in plant's registration (registrations/*.hpp) defines its scenarios.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace pinnpid::scenarios {

struct ReferenceStep {
  double time;              // from this time on [s]
  Eigen::VectorXd target;   // the reference state (velocities 0)
};

// A change of the simulated plant during a run (an inflow disturbance, a heavier payload, a
// clogged outlet): from `time` [s] on, these of its parameters, by the names of its Params
// (plants/named_parameters.hpp), are set. The controllers are not told.
struct PlantChange {
  double time = 0.0;
  std::vector<std::pair<std::string, double>> parameters;
};

struct Scenario {
  std::string name;
  std::string description;
  std::string plant;  // a built-in plant's name (builtin_plants.hpp)
  double dt = 0.2;
  double duration = 40.0;
  Eigen::VectorXd x0;
  std::vector<ReferenceStep> reference;  // piecewise constant, first step at t = 0
  std::vector<int> controlled;           // state indices the PID acts on (and the metrics use)
  // (P6) weights and boxes.
  Eigen::VectorXd state_weight;   // diagonal of Q (= Q_T)
  Eigen::VectorXd input_weight;   // diagonal of R
  Eigen::VectorXd input_lower, input_upper;
  Eigen::VectorXd gain_lower, gain_upper;  // [Kp..., Ki..., Kd...]
  std::vector<std::string> gain_names;
  int horizon = 20;
  // The `offset-free` preset's horizon (steps). 10 where the plant's dynamics fit in them: more
  // bars met at 100 deterministic iterations (with mu = 1e-3, 10 steps: 74 of 87; 5, 15, 20: 69,
  // 70, 69) and at both budgets, where an iteration costs half the 20's (docs/results.md, "The
  // horizon"). A plant whose inputs take longer to show sets more (its registration says why).
  int offset_free_horizon = 10;
  int max_iterations = 16000;
  // mu of Theta. The paper uses 1; 0.01 measured better in every scenario (README), so it is
  // this project's default; `pinnpid-sim --mu 1` runs the paper's value.
  double regularization = 0.01;
  // The paper's fixed-gain PID for this plant.
  Eigen::VectorXd fixed_gains;
  // The fixed gains a practitioner would tune: the lowest IAE of a grid search with this PID law
  // on the CVODE plant (tools/tune_fixed_pid.py states the grid, finds them and, with --check,
  // that they are still the grid's best). Controller "tuned".
  Eigen::VectorXd tuned_gains;
  // The scenario on which tuned_gains were tuned: this one's name, or that of the scenario
  // whose task it shares (tools/tune_fixed_pid.py tunes those that name themselves).
  std::string tuned_on;
  // tools/control_bars.py checks this scenario, from x0 and from each of these initial states
  // ("regulation from other initial states").
  bool control_bars = true;
  std::vector<Eigen::VectorXd> bar_initial_states;
  // Sensor noise: measured = x .* (1 + noise * N(0, 1)), per coordinate.
  double noise = 0.0;
  // Stability-constrained variant (MSD Routh-Hurwitz barrier).
  bool stability_constraint = false;
  // Frozen-gain disturbance test: from freeze_time on the gains stay at their value then and
  // the load disturbance is added to the plant input. freeze_time < 0: none.
  double freeze_time = -1.0;
  double disturbance = 0.0;
  // Changes of the plant during the run, part of the experiment (e.g. a disturbance step);
  // in time order.
  std::vector<PlantChange> plant_changes;

  int state_size() const { return static_cast<int>(x0.size()); }
  int input_size() const { return static_cast<int>(input_lower.size()); }
  int steps() const;
  // The reference at time t (the step active at t).
  Eigen::VectorXd reference_at(double t) const;
  // Columns: reference at t + j dt, j = 0..horizon.
  Eigen::MatrixXd reference_window(double t, int horizon) const;
};

// The scenarios of every built-in plant, by name; throws std::invalid_argument (listing the names) for an unknown one.
const Scenario& find_scenario(const std::string& name);
const std::vector<Scenario>& all_scenarios();

}  // namespace pinnpid::scenarios
