// What the tool chain knows about a built-in plant, in one place: a specialisation of
// PlantRegistration<Plant> per plant (registrations/*.hpp), listed once in builtin_plants.hpp.
// Scenario dispatch, pinnpid-sim, the report, the Python bindings (and through them the
// trainer and the plots) read these; none of them names a plant.
//
// A registration has
//   using Plant                     the model class (cpp/include/pinnpid/plants/): f, dfdx,
//                                   dfdu, its boxes, its name() and Params (with for_each)
//   kHiddenWidth, kHiddenLayers     the architecture of the committed model models/<name>.pinn:
//                                   the trainer's default and the controller's compiled
//                                   fixed-size network (FixedNet below)
//   kDt                             the control interval of its scenarios and its model
//   kClassName, kSummary            its class in the Python module and that class's docstring
//   presets()                       named Params besides the defaults (Python: preset="NAME")
//   state_names(), input_names()
//   controlled()                    the state coordinate input i acts on
//   gain_names()                    the PID gains in the controller's order
//   with_payload(factor)            the plant after the payload fault (a heavier load)
//   stability_constraint()          the gain constraint of its "-stable" scenarios (a gain
//                                   constraint type; NoGainConstraint: the plant has none)
//   second_order()                  M s^2 + D s + K where the plant is one (the frozen-gain loop
//                                   analysis of the report); std::nullopt otherwise
//   scenarios()                     its closed-loop experiments
//   validation_trajectory()         the validation tool's test trajectory (python -m
//                                   pinnpid.train.validate, the training reports)
#pragma once

#include <initializer_list>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "pinnpid/mlp.hpp"
#include "scenario.hpp"

namespace pinnpid::scenarios {

template <class Plant>
struct PlantRegistration;

// A scalar plant M s^2 + D s + K from its input to its controlled coordinate.
struct SecondOrderPlant {
  double mass;
  double damping;
  double stiffness;
};

// The grid of fixed gains that tools/tune_fixed_pid.py searches for the `tuned` PID: every
// (Kp, Ki, Kd) of kp x ki x kd, the same on every input (as a practitioner tunes one loop type).
struct FixedPidGrid {
  std::vector<double> kp, ki, kd;
};

// A test trajectory of the validation tool: `inputs` (one row per interval of dT) held from x0.
struct ValidationTrajectory {
  std::string name;  // its key in validation reports
  Eigen::VectorXd x0;
  Eigen::MatrixXd inputs;
};

// The compiled fixed-size network of a registration's committed model.
template <class Registration, typename Scalar = double>
using FixedNet = Mlp<Scalar, 1 + Registration::Plant::kStateSize + Registration::Plant::kInputSize,
                     Registration::kHiddenWidth, Registration::kHiddenLayers, Registration::Plant::kStateSize>;

inline Eigen::VectorXd vector_of(std::initializer_list<double> values) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(values.size()));
  Eigen::Index i = 0;
  for (double value : values) v(i++) = value;
  return v;
}

}  // namespace pinnpid::scenarios
