// Axis-aligned boxes: the state and input sets a plant model (and a PINN trained on it) is
// valid on.
#pragma once

#include <Eigen/Core>

namespace pinnpid {

template <typename Scalar, int N>
struct Box {
  using Vector = Eigen::Matrix<Scalar, N, 1>;

  Vector lower;
  Vector upper;

  static constexpr int size() noexcept { return N; }

  // Closed box: a point on the boundary is inside, so a saturated input (|u| = bound) counts
  // as admissible.
  bool contains(const Vector& point) const noexcept {
    return (point.array() >= lower.array()).all() && (point.array() <= upper.array()).all();
  }

  Vector clamp(const Vector& point) const noexcept {
    return point.cwiseMax(lower).cwiseMin(upper);
  }

  Vector center() const noexcept { return Scalar(0.5) * (lower + upper); }
  Vector width() const noexcept { return upper - lower; }

  template <typename Other>
  Box<Other, N> cast() const {
    return Box<Other, N>{lower.template cast<Other>(), upper.template cast<Other>()};
  }
};

}  // namespace pinnpid
