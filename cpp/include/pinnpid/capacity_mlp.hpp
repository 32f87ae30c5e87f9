// CapacityMlp: the tanh MLP of a controller model z = [t, x, u] -> x(t) whose sizes are read
// from the weight file at setup (n states, m inputs, any hidden widths) inside a capacity fixed
// at compile time (MaxStates, MaxInputs, MaxWidth, MaxLayers). One compiled AdaptivePid serves
// every model that fits: the Python bindings and pinnpid-sim --model use it for files the
// fixed-size Mlp types do not match. The embedded path stays the fixed-size Mlp, whose sizes
// let the compiler unroll the small products.
//
// Same model and evaluation code as Mlp (detail/mlp_evaluation.hpp), so for the same weights
// forward() and the Jacobian are Mlp's to the last bit as measured (Eigen may pick other product
// kernels for other leading dimensions, so that is not promised), and the vector-Jacobian
// product, Mlp's own fixed-size one in Mlp, agrees to rounding. The
// weights live on the heap, allocated once by from_weights(); the Workspace and Trace are
// fixed-capacity objects (no heap), so evaluation never allocates. A model beyond the capacity
// is refused by from_weights() with a kSizeMismatch error naming the limit.
#pragma once

#include <array>
#include <cstddef>
#include <type_traits>

#include <Eigen/Core>

#include "pinnpid/detail/mlp_evaluation.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp_common.hpp"

#if PINNPID_HAS_SETUP_API
#include <string>
#include <vector>

#include "pinnpid/mlp_weights.hpp"
#endif

namespace pinnpid {

template <typename ScalarType, int MaxStates = 8, int MaxInputs = 4, int MaxWidth = 128, int MaxLayers = 6>
class CapacityMlp {
  static_assert(std::is_floating_point<ScalarType>::value, "CapacityMlp needs a floating-point Scalar");
  static_assert(MaxStates >= 1 && MaxInputs >= 1 && MaxWidth >= 1 && MaxLayers >= 1,
                "CapacityMlp needs capacities >= 1");

 public:
  using Scalar = ScalarType;
  // Runtime sizes: input_size() = 1 + n + m, output_size() = n.
  static constexpr int kInputSize = Eigen::Dynamic;
  static constexpr int kOutputSize = Eigen::Dynamic;
  static constexpr int kMaxStates = MaxStates;
  static constexpr int kMaxInputs = MaxInputs;
  static constexpr int kMaxInputSize = 1 + MaxStates + MaxInputs;
  static constexpr int kMaxOutputSize = MaxStates;
  static constexpr int kMaxWidth = MaxWidth;
  static constexpr int kMaxLayers = MaxLayers;

  using Input = Eigen::Matrix<Scalar, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxInputSize, 1>;
  using Output = Eigen::Matrix<Scalar, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxOutputSize, 1>;
  using Jacobian = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxOutputSize, kMaxInputSize>;

  // Scratch of one evaluation, for any model within the capacity. Fixed size, no heap; the
  // matrices have leading dimension MaxWidth.
  class Workspace {
   public:
    Scalar* scaled_input() noexcept { return scaled_input_.data(); }
    Scalar* activation(int l) noexcept { return activation_.data() + static_cast<std::size_t>(l) * MaxWidth; }
    Scalar* derivative() noexcept { return derivative_.data(); }
    Scalar* tangent(int slot) noexcept { return tangent_[static_cast<std::size_t>(slot)].data(); }
    static constexpr Eigen::Index tangent_stride() noexcept { return MaxWidth; }
    Scalar* adjoint(int slot) noexcept { return adjoint_[static_cast<std::size_t>(slot)].data(); }
    static constexpr Eigen::Index adjoint_stride() noexcept { return MaxWidth; }
    Scalar* plain_output() noexcept { return plain_output_.data(); }
    Scalar* plain_jacobian() noexcept { return plain_jacobian_.data(); }

   private:
    std::array<Scalar, kMaxInputSize> scaled_input_{};
    std::array<Scalar, static_cast<std::size_t>(MaxWidth) * MaxLayers> activation_{};
    std::array<Scalar, MaxWidth> derivative_{};
    std::array<std::array<Scalar, static_cast<std::size_t>(MaxWidth) * kMaxInputSize>, 2> tangent_{};
    std::array<std::array<Scalar, static_cast<std::size_t>(MaxWidth) * kMaxOutputSize>, 2> adjoint_{};
    std::array<Scalar, kMaxOutputSize> plain_output_{};
    std::array<Scalar, static_cast<std::size_t>(kMaxOutputSize) * kMaxInputSize> plain_jacobian_{};
  };

  // What a vector-Jacobian product needs of one evaluation: the hidden activations (layer l
  // at l * MaxWidth) and the plain output. Fixed size.
  struct Trace {
    std::array<Scalar, static_cast<std::size_t>(MaxWidth) * MaxLayers> activation{};
    std::array<Scalar, kMaxOutputSize> plain{};
  };

  // An empty model; usable only after assignment from from_weights().
  CapacityMlp() = default;

  // ---- evaluation (real time) ----------------------------------------------------------------
  // z must hold input_size() entries; y and J are resized (within their capacity, no heap).

  void forward(const Input& z, Output& y, Workspace& ws) const noexcept {
    y.resize(output_size());
    detail::propagate_hidden<false>(net_, z.data(), ws);
    detail::compute_plain_output(net_, ws);
    detail::apply_output_form(net_.output_form(), input_size(), output_size(), z.data(), ws.plain_output(), y.data());
  }

  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J, Workspace& ws) const noexcept {
    y.resize(output_size());
    J.resize(output_size(), input_size());
    detail::propagate_hidden<true>(net_, z.data(), ws);
    detail::compute_plain_output(net_, ws);
    detail::compute_plain_jacobian(net_, ws);
    detail::apply_output_form(net_.output_form(), input_size(), output_size(), z.data(), ws.plain_output(), y.data());
    detail::apply_output_form_jacobian(net_.output_form(), input_size(), output_size(), z.data(), ws.plain_output(),
                                       ws.plain_jacobian(), J.data(), J.outerStride());
  }

  // forward(), keeping the evaluation's Trace.
  void forward_traced(const Input& z, Output& y, Trace& trace, Workspace& ws) const noexcept {
    forward(z, y, ws);
    for (int l = 0; l < hidden_layers(); ++l) {
      const Scalar* source = ws.activation(l);
      Scalar* target = trace.activation.data() + static_cast<std::size_t>(l) * MaxWidth;
      for (int k = 0; k < hidden_width(l); ++k) target[k] = source[k];
    }
    for (int i = 0; i < output_size(); ++i) trace.plain[static_cast<std::size_t>(i)] = ws.plain_output()[i];
  }

  // gz = (d y / d z)^T gy at the evaluation `trace` recorded for input z.
  void vector_jacobian_product(const Input& z, const Trace& trace, const Output& gy, Input& gz) const noexcept {
    gz.resize(input_size());
    detail::vector_jacobian_product<MaxWidth, kMaxOutputSize>(net_, z.data(), trace.activation.data(), MaxWidth,
                                                              trace.plain.data(), gy.data(), gz.data());
  }

  // ---- inspection -----------------------------------------------------------------------------

  int input_size() const noexcept { return net_.input_size(); }
  int output_size() const noexcept { return net_.output_size(); }
  int state_size() const noexcept { return output_size(); }
  int control_input_size() const noexcept { return input_size() - 1 - output_size(); }
  int hidden_layers() const noexcept { return net_.hidden_layers(); }
  int hidden_width(int l) const noexcept { return net_.hidden_width(l); }
  const std::vector<int>& layer_sizes() const noexcept { return net_.layer_sizes(); }
  OutputForm output_form() const noexcept { return net_.output_form(); }
  // The runtime-sized model holding the weights.
  const DynamicMlp<Scalar>& weights() const noexcept { return net_; }

  static constexpr const char* scalar_name() noexcept { return DynamicMlp<Scalar>::scalar_name(); }

#if PINNPID_HAS_SETUP_API
  // Validates `weights` and their test vector (as Mlp::from_weights does), and requires a
  // controller model within the capacity: input = 1 + n + m with 1 <= n <= MaxStates and
  // 1 <= m <= MaxInputs, at most MaxLayers hidden layers of at most MaxWidth each.
  static CapacityMlp from_weights(const MlpWeights& weights) {
    validate_weights(weights);
    const int n = weights.output_size();
    const int m = weights.input_size() - 1 - n;
    const auto refuse = [&](const std::string& what) {
      throw WeightFileError(WeightFileErrorCode::kSizeMismatch, type_name() + ": " + what);
    };
    if (n > MaxStates) refuse(std::to_string(n) + " states exceed the limit of " + std::to_string(MaxStates));
    if (m < 1) {
      refuse("a controller model needs the input [t, x (" + std::to_string(n) + "), u (at least 1)], the weights have " +
             std::to_string(weights.input_size()) + " inputs");
    }
    if (m > MaxInputs) refuse(std::to_string(m) + " inputs exceed the limit of " + std::to_string(MaxInputs));
    if (weights.hidden_layers() > MaxLayers) {
      refuse(std::to_string(weights.hidden_layers()) + " hidden layers exceed the limit of " + std::to_string(MaxLayers));
    }
    for (int l = 0; l < weights.hidden_layers(); ++l) {
      const int width = weights.layer_sizes[static_cast<std::size_t>(l) + 1];
      if (width > MaxWidth) {
        refuse("hidden layer " + std::to_string(l + 1) + " has width " + std::to_string(width) +
               ", beyond the limit of " + std::to_string(MaxWidth));
      }
    }
    CapacityMlp net;
    net.net_ = DynamicMlp<Scalar>::from_weights(weights);
    Workspace ws;
    check_test_vector(weights, test_vector_tolerance<Scalar>(), scalar_name(),
                      [&](const double* z_values, double* y_values, double* jacobian_values) {
                        Input z(weights.input_size());
                        for (Eigen::Index j = 0; j < z.size(); ++j) z(j) = static_cast<Scalar>(z_values[j]);
                        Output y;
                        Jacobian J;
                        net.forward_and_jacobian(z, y, J, ws);
                        for (Eigen::Index i = 0; i < y.size(); ++i) {
                          y_values[i] = static_cast<double>(y(i));
                          for (Eigen::Index j = 0; j < z.size(); ++j) {
                            jacobian_values[i * z.size() + j] = static_cast<double>(J(i, j));
                          }
                        }
                      });
    return net;
  }

  static std::string type_name() {
    return std::string("CapacityMlp<") + scalar_name() + ", MaxStates=" + std::to_string(MaxStates) +
           ", MaxInputs=" + std::to_string(MaxInputs) + ", MaxWidth=" + std::to_string(MaxWidth) +
           ", MaxLayers=" + std::to_string(MaxLayers) + ">";
  }
#endif

 private:
  DynamicMlp<Scalar> net_;
};

}  // namespace pinnpid
