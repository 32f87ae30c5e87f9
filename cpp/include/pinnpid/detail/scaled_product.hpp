// C = diag(s) A B and C = diag(s) A^T B for the small, tall-times-thin products of the MLP
// Jacobians (Hidden x Hidden times Hidden x In in forward mode, W^T times Hidden x Out in
// reverse mode). Eigen's general product packs both operands on every call, which for a
// 64x64 * 64x7 product costs as much as the arithmetic. These kernels read the operands in
// place (the weights are column-major already) and keep a block of C in registers: 3 packets
// x 4 columns = 12 accumulators + 3 A packets + 1 broadcast = the 16 AVX registers. They reach
// the FMA peak of the machine on the 7-64x4-4 net, about twice Eigen's rate. Fusing the row
// scaling into the store saves the separate pass over C that the chain rule through tanh needs.
//
// Written on Eigen's packet layer, so they vectorise wherever Eigen does (SSE, AVX, NEON) and
// become scalar code elsewhere. Both Mlp and DynamicMlp use them, which keeps their Jacobians
// bit-identical.
#pragma once

#include <cstddef>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "pinnpid/detail/fused_multiply_add.hpp"

// The lambdas of the register blocks must inline even at -O2, where GCC's size heuristics
// would otherwise turn the unrolled blocks into calls with the accumulators in memory (6x
// slower).
#if defined(__GNUC__) || defined(__clang__)
#define PINNPID_INLINE_LAMBDA __attribute__((always_inline))
#else
#define PINNPID_INLINE_LAMBDA
#endif

namespace pinnpid {
namespace detail {

// Calls f(std::integral_constant<int, 0>{}), ..., f(std::integral_constant<int, N-1>{}):
// unrolling by construction, so that the accumulator arrays become registers at any -O level.
template <typename F, int... I>
EIGEN_ALWAYS_INLINE void unroll(F&& f, std::integer_sequence<int, I...>) {
  (f(std::integral_constant<int, I>{}), ...);
}
template <int N, typename F>
EIGEN_ALWAYS_INLINE void unroll(F&& f) {
  unroll(std::forward<F>(f), std::make_integer_sequence<int, N>{});
}

// One RowPackets x Cols block of C = diag(s) A B, at rows [0, RowPackets * PacketSize) of
// the pointers given.
template <typename Packet, int PacketSize, int RowPackets, int Cols, typename Scalar>
EIGEN_ALWAYS_INLINE void scaled_product_block(Eigen::Index depth, const Scalar* a, Eigen::Index lda,
                                              const Scalar* b, Eigen::Index ldb, const Scalar* row_scale,
                                              Scalar* c, Eigen::Index ldc) noexcept {
  namespace ei = Eigen::internal;
  Packet acc[RowPackets][Cols];
  unroll<RowPackets>([&](auto r) PINNPID_INLINE_LAMBDA {
    unroll<Cols>([&](auto col) PINNPID_INLINE_LAMBDA { acc[r][col] = ei::pset1<Packet>(Scalar(0)); });
  });
  for (Eigen::Index k = 0; k < depth; ++k) {
    Packet a_k[RowPackets];
    unroll<RowPackets>([&](auto r) PINNPID_INLINE_LAMBDA {
      a_k[r] = ei::ploadu<Packet>(a + k * lda + r * PacketSize);
    });
    unroll<Cols>([&](auto col) PINNPID_INLINE_LAMBDA {
      const Packet b_k = ei::pset1<Packet>(b[k + col * ldb]);
      unroll<RowPackets>([&](auto r) PINNPID_INLINE_LAMBDA { acc[r][col] = multiply_add(a_k[r], b_k, acc[r][col]); });
    });
  }
  unroll<RowPackets>([&](auto r) PINNPID_INLINE_LAMBDA {
    const Packet scale = row_scale ? ei::ploadu<Packet>(row_scale + r * PacketSize) : ei::pset1<Packet>(Scalar(1));
    unroll<Cols>([&](auto col) PINNPID_INLINE_LAMBDA {
      ei::pstoreu(c + col * ldc + r * PacketSize, ei::pmul(scale, acc[r][col]));
    });
  });
}

// All columns of a band of RowPackets packets of rows: blocks of 4 columns, then the rest.
template <typename Packet, int PacketSize, int RowPackets, typename Scalar>
EIGEN_ALWAYS_INLINE void scaled_product_band(Eigen::Index cols, Eigen::Index depth, const Scalar* a, Eigen::Index lda,
                                             const Scalar* b, Eigen::Index ldb, const Scalar* row_scale, Scalar* c,
                                             Eigen::Index ldc) noexcept {
  auto block = [&](auto block_cols, Eigen::Index j) PINNPID_INLINE_LAMBDA {
    scaled_product_block<Packet, PacketSize, RowPackets, decltype(block_cols)::value>(
        depth, a, lda, b + j * ldb, ldb, row_scale, c + j * ldc, ldc);
  };
  Eigen::Index j = 0;
  for (; j + 4 <= cols; j += 4) block(std::integral_constant<int, 4>{}, j);
  switch (cols - j) {
    case 3: block(std::integral_constant<int, 3>{}, j); break;
    case 2: block(std::integral_constant<int, 2>{}, j); break;
    case 1: block(std::integral_constant<int, 1>{}, j); break;
    default: break;
  }
}

// C (rows x cols, leading dimension ldc) = diag(row_scale) A B with A rows x depth (lda) and
// B depth x cols (ldb), all column-major; row_scale == nullptr means no scaling. C must not
// overlap A, B or row_scale. Rows are covered by bands of 3 full packets, then single full
// packets, half packets and finally scalars, so every size is exact and no load runs past the
// operands.
template <typename Scalar>
void scaled_product(Eigen::Index rows, Eigen::Index cols, Eigen::Index depth, const Scalar* a, Eigen::Index lda,
                    const Scalar* b, Eigen::Index ldb, const Scalar* row_scale, Scalar* c, Eigen::Index ldc) noexcept {
  namespace ei = Eigen::internal;
  using Packet = typename ei::packet_traits<Scalar>::type;
  using HalfPacket = typename ei::packet_traits<Scalar>::half;
  constexpr int kPacketSize = ei::packet_traits<Scalar>::size;
  // sizeof rather than unpacket_traits<HalfPacket>: GCC warns (-Wignored-attributes) when a
  // vector type with alignment attributes is a template argument of a class template.
  constexpr int kHalfSize = static_cast<int>(sizeof(HalfPacket) / sizeof(Scalar));
  auto scale_at = [row_scale](Eigen::Index i) { return row_scale ? row_scale + i : nullptr; };
  Eigen::Index i = 0;
  for (; i + 3 * kPacketSize <= rows; i += 3 * kPacketSize) {
    scaled_product_band<Packet, kPacketSize, 3>(cols, depth, a + i, lda, b, ldb, scale_at(i), c + i, ldc);
  }
  for (; i + kPacketSize <= rows; i += kPacketSize) {
    scaled_product_band<Packet, kPacketSize, 1>(cols, depth, a + i, lda, b, ldb, scale_at(i), c + i, ldc);
  }
  if constexpr (kHalfSize < kPacketSize && kHalfSize > 1) {
    for (; i + kHalfSize <= rows; i += kHalfSize) {
      scaled_product_band<HalfPacket, kHalfSize, 1>(cols, depth, a + i, lda, b, ldb, scale_at(i), c + i, ldc);
    }
  }
  for (; i < rows; ++i) {
    scaled_product_band<Scalar, 1, 1>(cols, depth, a + i, lda, b, ldb, scale_at(i), c + i, ldc);
  }
}

// One RowCount x Cols block of C = diag(s) A^T B: C(i, j) = s(i) A.col(i) . B.col(j), each dot
// product accumulated over k in a packet and reduced at the end.
template <int RowCount, int Cols, typename Scalar>
EIGEN_ALWAYS_INLINE void scaled_transposed_block(Eigen::Index depth, const Scalar* a, Eigen::Index lda,
                                                 const Scalar* b, Eigen::Index ldb, const Scalar* row_scale,
                                                 Scalar* c, Eigen::Index c_row_stride,
                                                 Eigen::Index c_col_stride) noexcept {
  namespace ei = Eigen::internal;
  using Packet = typename ei::packet_traits<Scalar>::type;
  constexpr int kPacketSize = ei::packet_traits<Scalar>::size;
  const Eigen::Index packet_end = depth - depth % kPacketSize;
  Packet acc[RowCount][Cols];
  unroll<RowCount>([&](auto r) PINNPID_INLINE_LAMBDA {
    unroll<Cols>([&](auto col) PINNPID_INLINE_LAMBDA { acc[r][col] = ei::pset1<Packet>(Scalar(0)); });
  });
  for (Eigen::Index k = 0; k < packet_end; k += kPacketSize) {
    Packet a_k[RowCount];
    unroll<RowCount>([&](auto r) PINNPID_INLINE_LAMBDA { a_k[r] = ei::ploadu<Packet>(a + r * lda + k); });
    unroll<Cols>([&](auto col) PINNPID_INLINE_LAMBDA {
      const Packet b_k = ei::ploadu<Packet>(b + col * ldb + k);
      unroll<RowCount>([&](auto r) PINNPID_INLINE_LAMBDA { acc[r][col] = multiply_add(a_k[r], b_k, acc[r][col]); });
    });
  }
  unroll<RowCount>([&](auto r) PINNPID_INLINE_LAMBDA {
    unroll<Cols>([&](auto col) PINNPID_INLINE_LAMBDA {
      Scalar sum = ei::predux(acc[r][col]);
      for (Eigen::Index k = packet_end; k < depth; ++k) sum = multiply_add(a[r * lda + k], b[col * ldb + k], sum);
      c[r * c_row_stride + col * c_col_stride] = row_scale ? row_scale[r] * sum : sum;
    });
  });
}

// C (rows x cols, element (i, j) at c[i * c_row_stride + j * c_col_stride]) =
// diag(row_scale) A^T B with A depth x rows (lda) and B depth x cols (ldb), column-major;
// row_scale == nullptr means no scaling. The reverse-mode Jacobian needs W^T times a thin
// matrix: this reads W's columns in place instead of transposing W. C must not overlap the
// inputs.
template <typename Scalar>
void scaled_transposed_product(Eigen::Index rows, Eigen::Index cols, Eigen::Index depth, const Scalar* a,
                               Eigen::Index lda, const Scalar* b, Eigen::Index ldb, const Scalar* row_scale,
                               Scalar* c, Eigen::Index c_row_stride, Eigen::Index c_col_stride) noexcept {
  constexpr int kBlockRows = 3;
  constexpr int kBlockCols = 4;
  for (Eigen::Index j = 0; j < cols; j += kBlockCols) {
    const Eigen::Index block_cols = cols - j < kBlockCols ? cols - j : kBlockCols;
    auto block = [&](auto block_rows, auto columns, Eigen::Index i) PINNPID_INLINE_LAMBDA {
      scaled_transposed_block<decltype(block_rows)::value, decltype(columns)::value>(
          depth, a + i * lda, lda, b + j * ldb, ldb, row_scale ? row_scale + i : nullptr,
          c + i * c_row_stride + j * c_col_stride, c_row_stride, c_col_stride);
    };
    auto band = [&](auto block_rows, Eigen::Index i) PINNPID_INLINE_LAMBDA {
      switch (block_cols) {
        case 4: block(block_rows, std::integral_constant<int, 4>{}, i); break;
        case 3: block(block_rows, std::integral_constant<int, 3>{}, i); break;
        case 2: block(block_rows, std::integral_constant<int, 2>{}, i); break;
        default: block(block_rows, std::integral_constant<int, 1>{}, i); break;
      }
    };
    Eigen::Index i = 0;
    for (; i + kBlockRows <= rows; i += kBlockRows) band(std::integral_constant<int, kBlockRows>{}, i);
    for (; i < rows; ++i) band(std::integral_constant<int, 1>{}, i);
  }
}

}  // namespace detail
}  // namespace pinnpid
