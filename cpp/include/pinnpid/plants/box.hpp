// Axis-aligned boxes: the state and input sets a plant model (and a PINN trained on it) is
// valid on.
#pragma once

#include <Eigen/Core>

namespace pinnpid {

// N = Eigen::Dynamic with a capacity MaxN: runtime-sized, stored without heap.
template <typename Scalar, int N, int MaxN = N>
struct Box {
  using Vector = Eigen::Matrix<Scalar, N, 1, Eigen::ColMajor, MaxN, 1>;

  Vector lower;
  Vector upper;

  int size() const noexcept { return static_cast<int>(lower.size()); }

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
  Box<Other, N, MaxN> cast() const {
    return Box<Other, N, MaxN>{lower.template cast<Other>(), upper.template cast<Other>()};
  }
};

}  // namespace pinnpid
