// Mlp: the fixed-size tanh MLP of the real-time core, with a hand-written forward-mode
// Jacobian (and a reverse-mode one, cheaper when Out < In).
//
// Model (identical in DynamicMlp, documented with MlpWeights and in models/FORMAT.md):
//   s = (z - input_offset) .* input_scale
//   h_1 = tanh(W_0 s + b_0), h_{l+1} = tanh(W_l h_l + b_l), l = 1..Layers-1
//   y_plain = (W_out h_Layers + b_out) .* output_scale + output_offset
//   y = y_plain (kPlain)  or  y = z[1 : 1+Out] + z[0] * y_plain (kInitialStateResidual)
//
// Real-time contract of every evaluation function: noexcept, no heap allocation, no I/O, a
// fixed amount of work. All scratch lives in a caller-owned Workspace, so one const model can
// serve several threads, each with its own Workspace. The overloads without a Workspace put
// one on the stack (Workspace::kScalars scalars: about 7 KiB of floats for 7-64x4-4).
#pragma once

#include <array>
#include <cstddef>
#include <type_traits>

#include <Eigen/Core>

#include "pinnpid/detail/mlp_evaluation.hpp"
#include "pinnpid/mlp_common.hpp"

#if PINNPID_HAS_SETUP_API
#include <string>
#include <vector>

#include "pinnpid/mlp_weights.hpp"
#endif

namespace pinnpid {

template <typename ScalarType, int In, int Hidden, int Layers, int Out>
class Mlp {
  static_assert(std::is_floating_point<ScalarType>::value, "Mlp needs a floating-point Scalar");
  static_assert(In >= 1 && Hidden >= 1 && Layers >= 1 && Out >= 1,
                "Mlp needs In, Hidden, Layers (hidden layer count) and Out >= 1");

 public:
  using Scalar = ScalarType;
  static constexpr int kInputSize = In;
  static constexpr int kHiddenWidth = Hidden;
  static constexpr int kHiddenLayers = Layers;
  static constexpr int kOutputSize = Out;
  // Length of the flat parameter array of assign_parameters.
  static constexpr int kParameterCount =
      Hidden * In + Hidden + (Layers - 1) * (Hidden * Hidden + Hidden) + Out * Hidden + Out;

  using Input = Eigen::Matrix<Scalar, In, 1>;
  using Output = Eigen::Matrix<Scalar, Out, 1>;
  using Jacobian = Eigen::Matrix<Scalar, Out, In>;  // column-major unless Out == 1
  using HiddenVector = Eigen::Matrix<Scalar, Hidden, 1>;
  using InputWeight = Eigen::Matrix<Scalar, Hidden, In>;
  using HiddenWeight = Eigen::Matrix<Scalar, Hidden, Hidden>;
  using OutputWeight = Eigen::Matrix<Scalar, Out, Hidden>;

  // Scratch of one evaluation; content after a call is unspecified. Fixed size, no heap.
  class Workspace {
   public:
    static constexpr int kScalars = In + Layers * Hidden + Hidden + 2 * Hidden * In + 2 * Hidden * Out + Out + Out * In;

    Scalar* scaled_input() noexcept { return scaled_input_.data(); }
    Scalar* activation(int l) noexcept { return activation_.col(l).data(); }
    Scalar* derivative() noexcept { return derivative_.data(); }
    Scalar* tangent(int slot) noexcept { return tangent_[static_cast<std::size_t>(slot)].data(); }
    static constexpr Eigen::Index tangent_stride() noexcept { return Hidden; }
    Scalar* adjoint(int slot) noexcept { return adjoint_[static_cast<std::size_t>(slot)].data(); }
    static constexpr Eigen::Index adjoint_stride() noexcept { return Hidden; }
    Scalar* plain_output() noexcept { return plain_output_.data(); }
    Scalar* plain_jacobian() noexcept { return plain_jacobian_.data(); }
    const Scalar* activation(int l) const noexcept { return activation_.col(l).data(); }

   private:
    Input scaled_input_;
    Eigen::Matrix<Scalar, Hidden, Layers> activation_;
    HiddenVector derivative_;
    std::array<Eigen::Matrix<Scalar, Hidden, In>, 2> tangent_;   // d h_l / dz, forward mode
    std::array<Eigen::Matrix<Scalar, Hidden, Out>, 2> adjoint_;  // (d y_plain / d h_l)^T, reverse mode
    Output plain_output_;
    Eigen::Matrix<Scalar, Out, In> plain_jacobian_;  // column-major even when Out == 1
  };

  // All weights zero, identity scaling, kPlain: the model is y = 0.
  Mlp() noexcept { set_zero(); }

  // ---- evaluation (real time) ----------------------------------------------------------------

  void forward(const Input& z, Output& y, Workspace& ws) const noexcept {
    detail::propagate_hidden<false>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::apply_output_form(output_form_, In, Out, z.data(), ws.plain_output(), y.data());
  }

  // Forward mode: T_1 = diag(1 - h_1^2) W_0 diag(input_scale), T_{l+1} = diag(1 - h_{l+1}^2) W_l T_l,
  // d y_plain / dz = diag(output_scale) W_out T_Layers; then the output form's chain rule.
  void jacobian(const Input& z, Jacobian& J, Workspace& ws) const noexcept {
    detail::propagate_hidden<true>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian(*this, ws);
    store_jacobian(z, ws, J);
  }

  // One pass for both; bit-identical to forward() and jacobian() called separately.
  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J, Workspace& ws) const noexcept {
    detail::propagate_hidden<true>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian(*this, ws);
    detail::apply_output_form(output_form_, In, Out, z.data(), ws.plain_output(), y.data());
    store_jacobian(z, ws, J);
  }

  // Reverse mode: propagates the Out-column adjoint from the output back to the input, so the
  // hidden-layer work scales with Out instead of In (7-64x4-4: 4 instead of 7 columns). Equals
  // jacobian() up to rounding (another association of the same products); y is bit-identical
  // to forward().
  void forward_and_jacobian_reverse(const Input& z, Output& y, Jacobian& J, Workspace& ws) const noexcept {
    detail::propagate_hidden<false>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian_reverse(*this, ws);
    detail::apply_output_form(output_form_, In, Out, z.data(), ws.plain_output(), y.data());
    store_jacobian(z, ws, J);
  }
  void jacobian_reverse(const Input& z, Jacobian& J, Workspace& ws) const noexcept {
    detail::propagate_hidden<false>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian_reverse(*this, ws);
    store_jacobian(z, ws, J);
  }

  // ---- reverse-mode products (real time) --------------------------------------------------------

  // What a vector-Jacobian product needs of one evaluation: the hidden activations and the
  // plain output. Fixed size.
  struct Trace {
    Eigen::Matrix<Scalar, Hidden, Layers> activation;
    Output plain;
  };

  // forward(), keeping the evaluation's Trace.
  void forward_traced(const Input& z, Output& y, Trace& trace, Workspace& ws) const noexcept {
    detail::propagate_hidden<false>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::apply_output_form(output_form_, In, Out, z.data(), ws.plain_output(), y.data());
    for (int l = 0; l < Layers; ++l) {
      trace.activation.col(l) = Eigen::Map<const HiddenVector>(ws.activation(l));
    }
    trace.plain = Eigen::Map<const Output>(ws.plain_output());
  }

  // gz = (d y / d z)^T gy at the evaluation `trace` recorded for input z: one backward pass
  // (about the cost of forward), instead of the In columns of the forward-mode Jacobian.
  void vector_jacobian_product(const Input& z, const Trace& trace, const Output& gy, Input& gz) const noexcept {
    const bool residual = output_form_ == OutputForm::kInitialStateResidual;
    const Output g_plain = (residual ? Output(z(0) * gy) : gy).cwiseProduct(output_scale_);
    // lazyProduct: coefficient-wise kernels, which GCC 12 vectorises without the false
    // -Waggressive-loop-optimizations it reports inside Eigen's GEMV here.
    HiddenVector a = output_weight_.transpose().lazyProduct(g_plain);  // d / d h_L
    for (int l = Layers - 1; l >= 0; --l) {
      a = a.cwiseProduct((HiddenVector::Ones() - trace.activation.col(l).cwiseAbs2()));  // through tanh
      if (l > 0) a = hidden_weight_[static_cast<std::size_t>(l - 1)].transpose().lazyProduct(a).eval();
    }
    gz = scaled_input_weight_.transpose().lazyProduct(a);
    if (residual) {
      gz(0) += trace.plain.dot(gy);
      gz.template segment<Out>(1) += gy;
    }
  }

  // Convenience overloads with a Workspace on the stack.
  void forward(const Input& z, Output& y) const noexcept {
    Workspace ws;
    forward(z, y, ws);
  }
  Output forward(const Input& z) const noexcept {
    Output y;
    forward(z, y);
    return y;
  }
  void jacobian(const Input& z, Jacobian& J) const noexcept {
    Workspace ws;
    jacobian(z, J, ws);
  }
  Jacobian jacobian(const Input& z) const noexcept {
    Jacobian J;
    jacobian(z, J);
    return J;
  }
  void forward_and_jacobian(const Input& z, Output& y, Jacobian& J) const noexcept {
    Workspace ws;
    forward_and_jacobian(z, y, J, ws);
  }

  // ---- loading (setup time) -------------------------------------------------------------------

  // Heap-free loader for targets without a file system (used by the generated model headers).
  // `parameters` holds kParameterCount values: for each layer l = 0..Layers (the hidden layers,
  // then the output layer), W_l row-major (row i = output neuron i, as torch.nn.Linear.weight),
  // then b_l. The scaling arrays have In (input) and Out (output) entries. Source may be double
  // or float; values are rounded to Scalar. Returns false, leaving the model unchanged, if
  // `form` is not an OutputForm or is kInitialStateResidual with In < 1 + Out. Does not check
  // finiteness: the data is expected to come from a validated weight file.
  template <typename Source>
  [[nodiscard]] bool assign_parameters(const Source* parameters, const Source* input_offset,
                                       const Source* input_scale, const Source* output_offset,
                                       const Source* output_scale, OutputForm form) noexcept {
    if (!(form == OutputForm::kPlain || (form == OutputForm::kInitialStateResidual && In >= 1 + Out))) {
      return false;
    }
    const Source* p = parameters;
    p = read_row_major(p, input_weight_);
    p = read_vector(p, input_bias_);
    for (std::size_t l = 0; l + 1 < static_cast<std::size_t>(Layers); ++l) {
      p = read_row_major(p, hidden_weight_[l]);
      p = read_vector(p, hidden_bias_[l]);
    }
    p = read_row_major(p, output_weight_);
    read_vector(p, output_bias_);
    read_vector(input_offset, input_offset_);
    read_vector(input_scale, input_scale_);
    read_vector(output_offset, output_offset_);
    read_vector(output_scale, output_scale_);
    output_form_ = form;
    // The Jacobian needs W_0 diag(input_scale); folding it here once saves In * Hidden
    // multiplications per call. forward() keeps W_0 and scales z, as the model is defined.
    scaled_input_weight_ = input_weight_ * input_scale_.asDiagonal();
    return true;
  }

#if PINNPID_HAS_SETUP_API
  // Validates `weights` (validate_weights), requires its layer sizes to be exactly
  // {In, Hidden x Layers, Out} (kSizeMismatch otherwise), rounds them to Scalar and runs the
  // test vector through forward_and_jacobian (kTestVectorFailed if an entry is off by more
  // than test_vector_tolerance<Scalar>()).
  static Mlp from_weights(const MlpWeights& weights) {
    validate_weights(weights);
    require_layer_sizes(weights, layer_sizes(), type_name());
    Mlp net;
    const std::vector<double> flat = flat_parameters(weights);
    if (!net.assign_parameters(flat.data(), weights.input_offset.data(), weights.input_scale.data(),
                               weights.output_offset.data(), weights.output_scale.data(), weights.output_form)) {
      throw WeightFileError(WeightFileErrorCode::kMalformed, type_name() + " cannot use the output form");
    }
    Workspace ws;
    check_test_vector(weights, test_vector_tolerance<Scalar>(), scalar_name(),
                      [&](const double* z_values, double* y_values, double* jacobian_values) {
                        Input z;
                        for (int j = 0; j < In; ++j) z(j) = static_cast<Scalar>(z_values[j]);
                        Output y;
                        Jacobian J;
                        net.forward_and_jacobian(z, y, J, ws);
                        for (int i = 0; i < Out; ++i) {
                          y_values[i] = static_cast<double>(y(i));
                          for (int j = 0; j < In; ++j) jacobian_values[i * In + j] = static_cast<double>(J(i, j));
                        }
                      });
    return net;
  }

  // {In, Hidden, ..., Hidden, Out}.
  static std::vector<int> layer_sizes() {
    std::vector<int> sizes(static_cast<std::size_t>(Layers) + 2, Hidden);
    sizes.front() = In;
    sizes.back() = Out;
    return sizes;
  }

  static std::string type_name() {
    return std::string("Mlp<") + scalar_name() + ", In=" + std::to_string(In) + ", Hidden=" + std::to_string(Hidden) +
           ", Layers=" + std::to_string(Layers) + ", Out=" + std::to_string(Out) + ">";
  }
#endif

  static constexpr const char* scalar_name() noexcept {
    return std::is_same<Scalar, float>::value ? "float" : std::is_same<Scalar, double>::value ? "double" : "long double";
  }

  // ---- inspection -----------------------------------------------------------------------------

  const InputWeight& input_weight() const noexcept { return input_weight_; }
  const HiddenVector& input_bias() const noexcept { return input_bias_; }
  // The map from hidden layer l + 1 to l + 2, l = 0..Layers-2.
  const HiddenWeight& hidden_weight(int l) const noexcept { return hidden_weight_[static_cast<std::size_t>(l)]; }
  const HiddenVector& hidden_bias(int l) const noexcept { return hidden_bias_[static_cast<std::size_t>(l)]; }
  const OutputWeight& output_weight() const noexcept { return output_weight_; }
  const Output& output_bias() const noexcept { return output_bias_; }
  const Input& input_offset() const noexcept { return input_offset_; }
  const Input& input_scale() const noexcept { return input_scale_; }
  const Output& output_offset() const noexcept { return output_offset_; }
  const Output& output_scale() const noexcept { return output_scale_; }
  OutputForm output_form() const noexcept { return output_form_; }

  // Raw column-major storage in the layout of detail/mlp_evaluation.hpp.
  static constexpr int input_size() noexcept { return In; }
  static constexpr int output_size() noexcept { return Out; }
  static constexpr int hidden_layers() noexcept { return Layers; }
  static constexpr int hidden_width(int) noexcept { return Hidden; }
  const Scalar* weight_data(int l) const noexcept {
    return l == 0 ? input_weight_.data()
           : l == Layers ? output_weight_.data()
                         : hidden_weight_[static_cast<std::size_t>(l - 1)].data();
  }
  const Scalar* bias_data(int l) const noexcept {
    return l == 0 ? input_bias_.data()
           : l == Layers ? output_bias_.data()
                         : hidden_bias_[static_cast<std::size_t>(l - 1)].data();
  }
  const Scalar* scaled_input_weight_data() const noexcept { return scaled_input_weight_.data(); }
  const Scalar* input_offset_data() const noexcept { return input_offset_.data(); }
  const Scalar* input_scale_data() const noexcept { return input_scale_.data(); }
  const Scalar* output_offset_data() const noexcept { return output_offset_.data(); }
  const Scalar* output_scale_data() const noexcept { return output_scale_.data(); }

 private:
  void store_jacobian(const Input& z, Workspace& ws, Jacobian& J) const noexcept {
    // Jacobian is row-major when Out == 1 (an Eigen row vector); both layouts are then the same.
    detail::apply_output_form_jacobian(output_form_, In, Out, z.data(), ws.plain_output(), ws.plain_jacobian(),
                                       J.data(), Out);
  }

  template <typename Source, typename Matrix>
  static const Source* read_row_major(const Source* values, Matrix& matrix) noexcept {
    for (Eigen::Index i = 0; i < matrix.rows(); ++i) {
      for (Eigen::Index j = 0; j < matrix.cols(); ++j) matrix(i, j) = static_cast<Scalar>(*values++);
    }
    return values;
  }

  template <typename Source, typename Vector>
  static const Source* read_vector(const Source* values, Vector& vector) noexcept {
    for (Eigen::Index i = 0; i < vector.size(); ++i) vector(i) = static_cast<Scalar>(*values++);
    return values;
  }

  void set_zero() noexcept {
    input_weight_.setZero();
    scaled_input_weight_.setZero();
    input_bias_.setZero();
    for (auto& weight : hidden_weight_) weight.setZero();
    for (auto& bias : hidden_bias_) bias.setZero();
    output_weight_.setZero();
    output_bias_.setZero();
    input_offset_.setZero();
    input_scale_.setOnes();
    output_offset_.setZero();
    output_scale_.setOnes();
    output_form_ = OutputForm::kPlain;
  }

  InputWeight input_weight_;
  InputWeight scaled_input_weight_;  // input_weight_ diag(input_scale_)
  HiddenVector input_bias_;
  std::array<HiddenWeight, static_cast<std::size_t>(Layers - 1)> hidden_weight_;
  std::array<HiddenVector, static_cast<std::size_t>(Layers - 1)> hidden_bias_;
  OutputWeight output_weight_;
  Output output_bias_;
  Input input_offset_;
  Input input_scale_;
  Output output_offset_;
  Output output_scale_;
  OutputForm output_form_;
};

}  // namespace pinnpid
