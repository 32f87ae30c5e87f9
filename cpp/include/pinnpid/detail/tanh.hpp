// In-place tanh over an MLP layer. Eigen 3.4 vectorises tanh for float only; for double it
// calls std::tanh per entry, scalar, which made the 7-64x4-4 net's four tanh layers cost about
// as much as all its matrix products. The double version here is Cephes' tanh
// (rational approximation below |x| = 0.625, 1 - 2 / (exp(2|x|) + 1) above) on Eigen's
// vectorised exp: measured <= 1.4 ulp over [-30, 30] against long-double tanh (glibc's
// std::tanh: 2.1 ulp on the same points), NaN in -> NaN out, +-inf -> +-1, tanh(+-0) = +-0.
// float uses Eigen's own vectorised tanh (<= 5 ulp, NaN-propagating).
#pragma once

#include <cmath>
#include <type_traits>

#include <Eigen/Core>

#include "pinnpid/detail/fused_multiply_add.hpp"

namespace pinnpid {
namespace detail {

// Cephes tanh.c coefficients: tanh(x) = x + x^3 P(x^2) / Q(x^2) for |x| < 0.625.
constexpr double kTanhP0 = -9.64399179425052238628E-1;
constexpr double kTanhP1 = -9.92877231001918586564E1;
constexpr double kTanhP2 = -1.61468768441708447952E3;
constexpr double kTanhQ0 = 1.12811678491632931402E2;
constexpr double kTanhQ1 = 2.23548839060100448583E3;
constexpr double kTanhQ2 = 4.84406305325125486048E3;
constexpr double kTanhRationalLimit = 0.625;
// Below this, tanh(x) rounds to x; returning x there also keeps the sign of zero.
constexpr double kTanhIdentityLimit = 1e-9;

template <typename Packet>
EIGEN_ALWAYS_INLINE Packet tanh_double_packet(const Packet& x) noexcept {
  namespace ei = Eigen::internal;
  const Packet one = ei::pset1<Packet>(1.0);
  const Packet abs_x = ei::pabs(x);
  const Packet x2 = ei::pmul(x, x);
  Packet p = ei::pmadd(x2, ei::pset1<Packet>(kTanhP0), ei::pset1<Packet>(kTanhP1));
  p = ei::pmadd(p, x2, ei::pset1<Packet>(kTanhP2));
  Packet q = ei::padd(x2, ei::pset1<Packet>(kTanhQ0));
  q = ei::pmadd(q, x2, ei::pset1<Packet>(kTanhQ1));
  q = ei::pmadd(q, x2, ei::pset1<Packet>(kTanhQ2));
  // exp saturates at 709.78, so large |x| gives 1 - 2 / huge = 1; pexp passes NaN through.
  const Packet exp_2x = ei::pexp(ei::padd(abs_x, abs_x));
  // Both branches need one division; choosing its operands first halves the divider work.
  const Packet rational_branch = ei::pcmp_lt(abs_x, ei::pset1<Packet>(kTanhRationalLimit));
  const Packet quotient = ei::pdiv(ei::pselect(rational_branch, p, ei::pset1<Packet>(2.0)),
                                   ei::pselect(rational_branch, q, ei::padd(exp_2x, one)));
  const Packet rational = ei::pmadd(ei::pmul(x, x2), quotient, x);
  const Packet magnitude = ei::psub(one, quotient);
  const Packet exponential = ei::pselect(ei::pcmp_lt(x, ei::pzero(x)), ei::pnegate(magnitude), magnitude);
  const Packet near_zero = ei::pselect(ei::pcmp_lt(abs_x, ei::pset1<Packet>(kTanhIdentityLimit)), x, rational);
  return ei::pselect(rational_branch, near_zero, exponential);
}

// The same formulas for a single double (tails that do not fill a packet).
inline double tanh_double_scalar(double x) noexcept {
  const double abs_x = std::fabs(x);
  if (abs_x < kTanhIdentityLimit) return x;
  if (abs_x < kTanhRationalLimit) {
    const double x2 = x * x;
    const double p = multiply_add(multiply_add(x2, kTanhP0, kTanhP1), x2, kTanhP2);
    const double q = multiply_add(multiply_add(x2 + kTanhQ0, x2, kTanhQ1), x2, kTanhQ2);
    return multiply_add(x * x2, p / q, x);
  }
  if (!(abs_x == abs_x)) return x;  // NaN
  const double magnitude = 1.0 - 2.0 / (std::exp(2.0 * abs_x) + 1.0);
  return x < 0.0 ? -magnitude : magnitude;
}

// derivative[0 .. size) <- 1 - h^2 = tanh'(a) for h = tanh(a), with one rounding.
template <typename Scalar>
void tanh_derivative(const Scalar* h, Scalar* derivative, Eigen::Index size) noexcept {
  namespace ei = Eigen::internal;
  using Packet = typename ei::packet_traits<Scalar>::type;
  constexpr int kPacketSize = ei::packet_traits<Scalar>::size;
  const Eigen::Index packet_end = size - size % kPacketSize;
  const Packet one = ei::pset1<Packet>(Scalar(1));
  for (Eigen::Index i = 0; i < packet_end; i += kPacketSize) {
    const Packet value = ei::ploadu<Packet>(h + i);
    ei::pstoreu(derivative + i, multiply_add(ei::pnegate(value), value, one));
  }
  for (Eigen::Index i = packet_end; i < size; ++i) derivative[i] = multiply_add(-h[i], h[i], Scalar(1));
}

// values[0 .. size) <- tanh(values[0 .. size)).
template <typename Scalar>
void tanh_in_place(Scalar* values, Eigen::Index size) noexcept {
  if constexpr (std::is_same<Scalar, double>::value &&
                Eigen::internal::packet_traits<double>::Vectorizable &&
                Eigen::internal::packet_traits<double>::HasExp) {
    namespace ei = Eigen::internal;
    using Packet = typename ei::packet_traits<double>::type;
    constexpr int kPacketSize = ei::packet_traits<double>::size;
    const Eigen::Index packet_end = size - size % kPacketSize;
    for (Eigen::Index i = 0; i < packet_end; i += kPacketSize) {
      ei::pstoreu(values + i, tanh_double_packet(ei::ploadu<Packet>(values + i)));
    }
    for (Eigen::Index i = packet_end; i < size; ++i) values[i] = tanh_double_scalar(values[i]);
  } else if constexpr (std::is_same<Scalar, double>::value) {
    for (Eigen::Index i = 0; i < size; ++i) values[i] = tanh_double_scalar(values[i]);
  } else {
    Eigen::Map<Eigen::Array<Scalar, Eigen::Dynamic, 1>> array(values, size);
    array = array.tanh();
  }
}

}  // namespace detail
}  // namespace pinnpid
