// Saturation of the PID output to the input box, with its derivative, for the optimiser's
// rollout (see InputSaturation).
#pragma once

#include <cmath>

namespace pinnpid {
namespace detail {

// log(1 + e^a) without overflow.
template <typename Scalar>
inline Scalar softplus(Scalar a) noexcept {
  using std::exp;
  using std::log1p;
  return (a > Scalar(0) ? a : Scalar(0)) + log1p(exp(-(a > Scalar(0) ? a : -a)));
}

template <typename Scalar>
inline Scalar logistic(Scalar a) noexcept {
  using std::exp;
  if (a >= Scalar(0)) return Scalar(1) / (Scalar(1) + exp(-a));
  const Scalar e = exp(a);
  return e / (Scalar(1) + e);
}

// Smooth clip of v to [lo, hi] with width s > 0: lo + s sp((v - lo)/s) - s sp((v - hi)/s).
// Writes du/dv to *slope.
template <typename Scalar>
inline Scalar smooth_clip(Scalar v, Scalar lo, Scalar hi, Scalar s, Scalar* slope) noexcept {
  const Scalar a = (v - lo) / s;
  const Scalar b = (v - hi) / s;
  *slope = logistic(a) - logistic(b);
  return lo + s * (softplus(a) - softplus(b));
}

template <typename Scalar>
inline Scalar hard_clip(Scalar v, Scalar lo, Scalar hi, Scalar* slope) noexcept {
  if (v < lo) {
    *slope = Scalar(0);
    return lo;
  }
  if (v > hi) {
    *slope = Scalar(0);
    return hi;
  }
  *slope = Scalar(1);
  return v;
}

// Clip that maps NaN to `fallback` (itself inside [lo, hi]): the last line of defence that
// keeps a non-finite value from the actuator.
template <typename Scalar>
inline Scalar safe_clip(Scalar v, Scalar lo, Scalar hi, Scalar fallback) noexcept {
  if (v != v) return fallback;
  return v < lo ? lo : (v > hi ? hi : v);
}

}  // namespace detail
}  // namespace pinnpid
