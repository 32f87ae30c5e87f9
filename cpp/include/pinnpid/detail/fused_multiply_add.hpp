// a * b + c with the rounding fixed by the target, not by the optimiser. With hardware FMA,
// compilers contract a * b + c into an FMA where they see fit (GCC's default
// -ffp-contract=fast), and whether they do can depend on the inlining context: the same model
// then gives results differing in the last bit between call sites, or between Mlp and
// DynamicMlp. Spelling the FMA out where the hardware has one, and the plain expression where
// it has none (nothing to contract into), leaves the compiler no choice.
#pragma once

#include <cmath>

#include <Eigen/Core>

namespace pinnpid {
namespace detail {

inline float multiply_add(float a, float b, float c) noexcept {
#if defined(__FP_FAST_FMAF) || defined(FP_FAST_FMAF)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}

inline double multiply_add(double a, double b, double c) noexcept {
#if defined(__FP_FAST_FMA) || defined(FP_FAST_FMA)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}

// Eigen packets: pmadd is the FMA instruction where there is one, mul + add where not.
template <typename Packet>
EIGEN_ALWAYS_INLINE Packet multiply_add(const Packet& a, const Packet& b, const Packet& c) noexcept {
  return Eigen::internal::pmadd(a, b, c);
}

}  // namespace detail
}  // namespace pinnpid
