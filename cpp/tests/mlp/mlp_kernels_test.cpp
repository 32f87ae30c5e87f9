// The hand-written kernels under the MLP: the register-blocked products (every row, column and
// depth remainder path, with and without row scaling, strided operands) and the vectorised tanh.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "pinnpid/detail/scaled_product.hpp"
#include "pinnpid/detail/tanh.hpp"

namespace pinnpid {
namespace {

template <typename Scalar>
std::vector<Scalar> random_values(std::size_t count, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::vector<Scalar> values(count);
  for (Scalar& v : values) v = static_cast<Scalar>(uniform(rng));
  return values;
}

// Each entry within a forward-error bound of the long-double result: a sum of `depth` products
// of magnitude <= 1 loses at most ~depth * eps relative to sum |a||b| (+1 rounding for the scale).
template <typename Scalar>
void check_products(int rows, int cols, int depth, bool scaled, std::mt19937_64& rng) {
  const int lda = rows + 3, ldb = depth + 2, ldc = rows + 1;  // strided: leading dims exceed sizes
  const std::vector<Scalar> a = random_values<Scalar>(static_cast<std::size_t>(lda * depth), rng);
  const std::vector<Scalar> a_t = random_values<Scalar>(static_cast<std::size_t>((depth + 1) * rows), rng);  // depth x rows
  const std::vector<Scalar> b = random_values<Scalar>(static_cast<std::size_t>(ldb * cols), rng);
  const std::vector<Scalar> scale = random_values<Scalar>(static_cast<std::size_t>(rows), rng);
  const Scalar sentinel = Scalar(12345);
  std::vector<Scalar> c(static_cast<std::size_t>(ldc * cols), sentinel);
  std::vector<Scalar> c_t(static_cast<std::size_t>(ldc * cols), sentinel);
  detail::scaled_product<Scalar>(rows, cols, depth, a.data(), lda, b.data(), ldb, scaled ? scale.data() : nullptr,
                                 c.data(), ldc);
  // Transposed variant, result stored row-major (row stride cols) to exercise both strides.
  std::vector<Scalar> c_rows(static_cast<std::size_t>(rows * cols + 1), sentinel);
  detail::scaled_transposed_product<Scalar>(rows, cols, depth, a_t.data(), depth + 1, b.data(), ldb,
                                            scaled ? scale.data() : nullptr, c_rows.data(), cols, 1);
  const double eps = std::numeric_limits<Scalar>::epsilon();
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) {
      long double exact = 0, magnitude = 0, exact_t = 0, magnitude_t = 0;
      for (int k = 0; k < depth; ++k) {
        const long double b_kj = b[static_cast<std::size_t>(k + j * ldb)];
        const long double product = a[static_cast<std::size_t>(i + k * lda)] * b_kj;
        exact += product;
        magnitude += std::fabs(product);
        const long double product_t = a_t[static_cast<std::size_t>(k + i * (depth + 1))] * b_kj;
        exact_t += product_t;
        magnitude_t += std::fabs(product_t);
      }
      const long double s = scaled ? scale[static_cast<std::size_t>(i)] : 1.0L;
      const double bound = (depth + 2) * eps * static_cast<double>(magnitude * std::fabs(s)) + 1e-300;
      const double bound_t = (depth + 2) * eps * static_cast<double>(magnitude_t * std::fabs(s)) + 1e-300;
      EXPECT_LE(std::fabs(static_cast<double>(c[static_cast<std::size_t>(i + j * ldc)] - s * exact)), bound)
          << rows << "x" << cols << "x" << depth << " at " << i << "," << j;
      EXPECT_LE(std::fabs(static_cast<double>(c_rows[static_cast<std::size_t>(i * cols + j)] - s * exact_t)), bound_t)
          << "transposed " << rows << "x" << cols << "x" << depth << " at " << i << "," << j;
    }
    // Padding rows between leading dimension and size are never written.
    for (int j = 0; j < cols; ++j) EXPECT_EQ(c[static_cast<std::size_t>(rows + j * ldc)], sentinel);
  }
  EXPECT_EQ(c_rows.back(), sentinel);
}

TEST(MlpKernelTest, ProductsAreExactUpToRoundingForAllRemainders) {
  std::mt19937_64 rng(5);
  for (int rows = 1; rows <= 27; rows += (rows < 13 ? 1 : 7)) {
    for (int cols = 1; cols <= 9; ++cols) {
      for (const int depth : {1, 2, 3, 5, 8, 13, 64}) {
        for (const bool scaled : {false, true}) {
          check_products<double>(rows, cols, depth, scaled, rng);
          check_products<float>(rows, cols, depth, scaled, rng);
        }
      }
    }
  }
}

double ulps(double got, long double exact) {
  const double rounded = static_cast<double>(exact);
  const double ulp = std::nextafter(std::fabs(rounded), std::numeric_limits<double>::infinity()) - std::fabs(rounded);
  return static_cast<double>(std::fabs(static_cast<long double>(got) - exact) / ulp);
}

// x = +-10^e with e uniform in [-10, 1.5]: every branch of the approximation and its seams.
TEST(MlpKernelTest, DoubleTanhIsWithinOneAndAHalfUlp) {
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> exponent(-10.0, 1.5), sign(-1.0, 1.0);
  constexpr int kCount = 200000;
  std::vector<double> x(kCount);
  for (double& v : x) v = std::copysign(std::pow(10.0, exponent(rng)), sign(rng));
  x[0] = 0.625;  // the branch seam, both sides
  x[1] = std::nextafter(0.625, 0.0);
  x[2] = -0.625;
  x[3] = 1e-9;
  std::vector<double> y = x;
  detail::tanh_in_place(y.data(), kCount);
  double worst = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) worst = std::max(worst, ulps(y[i], std::tanh(static_cast<long double>(x[i]))));
  EXPECT_LE(worst, 1.5);
  // The scalar tail (sizes not filling a packet) uses the same formulas.
  std::vector<double> tail(x.begin(), x.begin() + 3);
  detail::tanh_in_place(tail.data(), 3);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_LE(ulps(tail[i], std::tanh(static_cast<long double>(x[i]))), 1.5);
}

TEST(MlpKernelTest, TanhSpecialValues) {
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> x{std::nan(""), inf, -inf, 800.0, -800.0, 0.0, -0.0, 5e-324};
  detail::tanh_in_place(x.data(), static_cast<Eigen::Index>(x.size()));
  EXPECT_TRUE(std::isnan(x[0]));
  EXPECT_EQ(x[1], 1.0);
  EXPECT_EQ(x[2], -1.0);
  EXPECT_EQ(x[3], 1.0);
  EXPECT_EQ(x[4], -1.0);
  EXPECT_EQ(x[5], 0.0);
  EXPECT_TRUE(x[6] == 0.0 && std::signbit(x[6]));
  EXPECT_EQ(x[7], 5e-324);
  std::vector<float> xf{std::nanf(""), static_cast<float>(inf), -0.0f, 0.3f, 0.0f, 1e-30f, 20.0f, -3.0f, 0.7f};
  detail::tanh_in_place(xf.data(), static_cast<Eigen::Index>(xf.size()));
  EXPECT_TRUE(std::isnan(xf[0]));
  EXPECT_EQ(xf[1], 1.0f);
  EXPECT_TRUE(xf[2] == 0.0f && std::signbit(xf[2]));
  EXPECT_NEAR(xf[3], std::tanh(0.3f), 4e-7f);
  EXPECT_NEAR(xf[8], std::tanh(0.7f), 4e-7f);
}

}  // namespace
}  // namespace pinnpid
