// Definitions shared by the fixed-size Mlp, the runtime-sized DynamicMlp, the weight data and
// the generated model headers. Freestanding-friendly: no heap, no exceptions, no I/O, so that
// an MCU build can include it.
#pragma once

#include <cmath>

// The setup-time API (MlpWeights, from_weights, the weight file parser) reports errors with
// exceptions; builds without exceptions (-fno-exceptions, typical on MCUs) keep only the
// real-time core and the raw parameter loader.
#if defined(__cpp_exceptions) || defined(__EXCEPTIONS) || defined(_CPPUNWIND)
#define PINNPID_HAS_SETUP_API 1
#else
#define PINNPID_HAS_SETUP_API 0
#endif

namespace pinnpid {

// How the network output n (after output scaling: y_plain = n .* output_scale + output_offset)
// becomes the model output y for the input z = [t, x0 (Out entries), u...].
enum class OutputForm : int {
  // y = y_plain.
  kPlain = 0,
  // y = x0 + t * y_plain: phi(0, x0, u) = x0 holds exactly, whatever the weights. Needs
  // In >= 1 + Out.
  kInitialStateResidual = 1,
};

// Tolerance with which a loaded model must reproduce the test vector stored with its weights.
// The error of one entry is |got - expected| / max(1, |expected|); the check fails when the
// largest such error over all outputs and Jacobian entries of all samples exceeds this.
// double: the reference is computed in float64 from the same weights, so only summation order
// and libm differ (~1e-15); 1e-9 leaves room for that and still catches any wrong weight, scale
// or output form. float: evaluating in float32 is expected to lose ~1e-6 relative accuracy
// through four 64-wide layers and output scales of ~10; 1e-3 rejects wrong models, not rounding.
template <typename Scalar>
constexpr double test_vector_tolerance() noexcept;
template <>
constexpr double test_vector_tolerance<double>() noexcept { return 1e-9; }
template <>
constexpr double test_vector_tolerance<float>() noexcept { return 1e-3; }

// The error measure of test_vector_tolerance, for one entry.
inline double test_vector_entry_error(double got, double expected) noexcept {
  const double magnitude = std::fabs(expected);
  const double error = std::fabs(got - expected) / (magnitude > 1.0 ? magnitude : 1.0);
  // NaN must fail the check, and NaN compares false with everything.
  return error == error ? error : HUGE_VAL;
}

}  // namespace pinnpid
