// The paper's controller weights and boxes (REFERENCE.md section 2), applied to an
// AdaptivePidSettings: shared by the controller tests and the benchmark.
#pragma once

namespace pinnpid_test {

// Manipulator regulation/servo: Q = diag(100, 100, 0.01, 0.01) (= Q_T), R = 0.01 I,
// U = [-0.48, 0.48]^2, F in [0, 3]^2 x [-3, 3]^2 x [0, 3]^2.
template <class Settings>
void set_manipulator_weights(Settings& s) {
  using Scalar = typename Settings::StateVector::Scalar;
  s.state_weight << Scalar(100), Scalar(100), Scalar(0.01), Scalar(0.01);
  s.terminal_weight = s.state_weight;
  s.input_weight.setConstant(Scalar(0.01));
  s.input_box.lower.setConstant(Scalar(-0.48));
  s.input_box.upper.setConstant(Scalar(0.48));
  s.gain_lower.resize(6);
  s.gain_upper.resize(6);
  s.gain_lower << 0, 0, -3, -3, 0, 0;
  s.gain_upper << 3, 3, 3, 3, 3, 3;
}

// MSD servo (the plant's M, D, K = 1, 0.5, 1): Q = diag(1000, 1) (= Q_T), R = 0.01, U = [-1, 1],
// F in [0, 5]^3.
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

}  // namespace pinnpid_test
