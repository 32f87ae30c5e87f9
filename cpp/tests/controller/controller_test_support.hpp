// Models and settings shared by the controller tests: the committed PINNs and the paper's
// weights and boxes (REFERENCE.md section 2).
#pragma once

#include <string>

#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"

namespace pinnpid_test {

template <typename Scalar>
using ManipulatorNet = pinnpid::Mlp<Scalar, 7, 64, 4, 4>;
template <typename Scalar>
using MsdNet = pinnpid::Mlp<Scalar, 4, 32, 3, 2>;

inline std::string model_path(const std::string& name) { return std::string(PINNPID_SOURCE_DIR) + "/models/" + name; }

template <typename Scalar>
pinnpid::PinnModel<ManipulatorNet<Scalar>> load_manipulator() {
  return pinnpid::load_pinn_model<ManipulatorNet<Scalar>>(model_path("manipulator.pinn"));
}
template <typename Scalar>
pinnpid::PinnModel<MsdNet<Scalar>> load_msd() {
  return pinnpid::load_pinn_model<MsdNet<Scalar>>(model_path("msd.pinn"));
}

// The paper's regulation/servo settings of the manipulator.
template <class Model>
auto manipulator_settings(const Model& model) {
  using Scalar = typename Model::Scalar;
  auto s = model.default_settings();
  s.state_weight << Scalar(100), Scalar(100), Scalar(0.01), Scalar(0.01);
  s.terminal_weight = s.state_weight;
  s.input_weight.setConstant(Scalar(0.01));
  s.input_box.lower.setConstant(Scalar(-0.48));
  s.input_box.upper.setConstant(Scalar(0.48));
  s.gain_lower.resize(6);
  s.gain_upper.resize(6);
  s.gain_lower << 0, 0, -3, -3, 0, 0;
  s.gain_upper << 3, 3, 3, 3, 3, 3;
  return s;
}

// The paper's MSD servo settings (the plant's M, D, K = 1, 0.5, 1).
template <class Settings>
void set_msd_weights(Settings& s) {
  using Scalar = typename Settings::StateVector::Scalar;
  s.state_weight << Scalar(1000), Scalar(1);
  s.terminal_weight = s.state_weight;
  s.input_weight.setConstant(Scalar(0.01));
  s.input_box.lower.setConstant(Scalar(-1));
  s.input_box.upper.setConstant(Scalar(1));
  s.gain_lower.setZero(3);
  s.gain_upper.setConstant(3, Scalar(5));
}

template <class Model>
auto msd_settings(const Model& model) {
  auto s = model.default_settings();
  set_msd_weights(s);
  return s;
}

}  // namespace pinnpid_test
