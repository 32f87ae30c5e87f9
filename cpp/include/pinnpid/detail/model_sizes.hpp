// The state and input sizes of a controller model z = [t, x (n), u (m)] -> x(t): compile-time
// constants for a fixed-size model (Mlp: kInputSize = 1 + n + m, kOutputSize = n), or runtime
// sizes inside a capacity for a model with kOutputSize == Eigen::Dynamic (CapacityMlp:
// kMaxStates, kMaxInputs, state_size(), control_input_size()). The controller's vectors are
// Eigen::Matrix<Scalar, N, 1, ColMajor, kMaxN, 1>: the same types as before for a fixed-size
// model, fixed-capacity runtime-sized ones (no heap) otherwise.
#pragma once

#include <Eigen/Core>

namespace pinnpid {
namespace detail {

template <class Model, bool Runtime = Model::kOutputSize == Eigen::Dynamic>
struct ModelSizes {
  static constexpr int N = Model::kOutputSize;
  static constexpr int M = Model::kInputSize - 1 - Model::kOutputSize;
  static constexpr int kMaxN = N;
  static constexpr int kMaxM = M;
  static constexpr int states(const Model&) noexcept { return N; }
  static constexpr int inputs(const Model&) noexcept { return M; }
};

template <class Model>
struct ModelSizes<Model, true> {
  static constexpr int N = Eigen::Dynamic;
  static constexpr int M = Eigen::Dynamic;
  static constexpr int kMaxN = Model::kMaxStates;
  static constexpr int kMaxM = Model::kMaxInputs;
  static int states(const Model& model) noexcept { return model.state_size(); }
  static int inputs(const Model& model) noexcept { return model.control_input_size(); }
};

// A matrix of Rows x Cols (either may be Eigen::Dynamic) within MaxRows x MaxCols, with Eigen's
// default storage order (a 1 x k matrix must be row-major).
template <typename Scalar, int Rows, int Cols, int MaxRows, int MaxCols>
using CapacityMatrix =
    Eigen::Matrix<Scalar, Rows, Cols, (Rows == 1 && Cols != 1) ? Eigen::RowMajor : Eigen::ColMajor, MaxRows, MaxCols>;

// 3 * size, or Dynamic.
constexpr int times_three(int size) noexcept { return size == Eigen::Dynamic ? Eigen::Dynamic : 3 * size; }

}  // namespace detail
}  // namespace pinnpid
