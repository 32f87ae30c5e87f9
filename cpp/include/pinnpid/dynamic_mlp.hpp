// DynamicMlp: the runtime-sized tanh MLP (any list of hidden widths), for tools, bindings and
// experiments whose architecture is not known at compile time. Same model, API and evaluation
// code as the fixed-size Mlp (detail/mlp_evaluation.hpp), so for the same weights the results
// are bit-identical. All buffers are sized when the model or its Workspace is built; the
// evaluation functions taking a Workspace never allocate.
#pragma once

#include <cstddef>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "pinnpid/detail/mlp_evaluation.hpp"
#include "pinnpid/mlp_common.hpp"
#include "pinnpid/mlp_weights.hpp"

namespace pinnpid {

template <typename ScalarType>
class DynamicMlp {
  static_assert(std::is_floating_point<ScalarType>::value, "DynamicMlp needs a floating-point Scalar");

 public:
  using Scalar = ScalarType;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Input = Vector;
  using Output = Vector;
  using Jacobian = Matrix;

  // Scratch of one evaluation, sized for one model at construction (the only allocation).
  class Workspace {
   public:
    explicit Workspace(const DynamicMlp& net) {
      const Eigen::Index widest = net.widest_hidden_layer();
      scaled_input_.resize(net.input_size());
      activations_.resize(widest, net.hidden_layers());
      derivative_.resize(widest);
      for (Matrix& tangent : tangent_) tangent.resize(widest, net.input_size());
      for (Matrix& adjoint : adjoint_) adjoint.resize(widest, net.output_size());
      plain_output_.resize(net.output_size());
      plain_jacobian_.resize(net.output_size(), net.input_size());
    }

    Scalar* scaled_input() noexcept { return scaled_input_.data(); }
    Scalar* activation(int l) noexcept { return activations_.col(l).data(); }
    Scalar* derivative() noexcept { return derivative_.data(); }
    Scalar* tangent(int slot) noexcept { return tangent_[slot].data(); }
    Eigen::Index tangent_stride() const noexcept { return tangent_[0].rows(); }
    Scalar* adjoint(int slot) noexcept { return adjoint_[slot].data(); }
    Eigen::Index adjoint_stride() const noexcept { return adjoint_[0].rows(); }
    Scalar* plain_output() noexcept { return plain_output_.data(); }
    Scalar* plain_jacobian() noexcept { return plain_jacobian_.data(); }

   private:
    Vector scaled_input_;
    Matrix activations_;  // column l: hidden layer l (its first hidden_width(l) entries)
    Vector derivative_;
    Matrix tangent_[2];  // widest x In: d h_l / dz in the top hidden_width(l) rows
    Matrix adjoint_[2];  // widest x Out: (d y_plain / d h_l)^T, reverse mode
    Vector plain_output_;
    Matrix plain_jacobian_;
  };

  // An empty model; usable only after assignment from from_weights().
  DynamicMlp() = default;

  // Same checks and test-vector verification as Mlp::from_weights, for any layer sizes.
  static DynamicMlp from_weights(const MlpWeights& weights) {
    validate_weights(weights);
    DynamicMlp net;
    net.layer_sizes_ = weights.layer_sizes;
    net.output_form_ = weights.output_form;
    const std::size_t layer_count = weights.weights.size();
    net.weights_.resize(layer_count);
    net.biases_.resize(layer_count);
    for (std::size_t l = 0; l < layer_count; ++l) {
      const Eigen::Index rows = weights.layer_sizes[l + 1];
      const Eigen::Index cols = weights.layer_sizes[l];
      net.weights_[l] =
          Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
              weights.weights[l].data(), rows, cols)
              .template cast<Scalar>();
      net.biases_[l] = Eigen::Map<const Eigen::VectorXd>(weights.biases[l].data(), rows).template cast<Scalar>();
    }
    auto to_vector = [](const std::vector<double>& values) {
      return Eigen::Map<const Eigen::VectorXd>(values.data(), static_cast<Eigen::Index>(values.size()))
          .template cast<Scalar>()
          .eval();
    };
    net.input_offset_ = to_vector(weights.input_offset);
    net.input_scale_ = to_vector(weights.input_scale);
    net.output_offset_ = to_vector(weights.output_offset);
    net.output_scale_ = to_vector(weights.output_scale);
    net.scaled_input_weight_ = net.weights_.front() * net.input_scale_.asDiagonal();

    Workspace ws(net);
    const Eigen::Index in = net.input_size();
    const Eigen::Index out = net.output_size();
    Vector z(in), y(out);
    Matrix J(out, in);
    check_test_vector(weights, test_vector_tolerance<Scalar>(), scalar_name(),
                      [&](const double* z_values, double* y_values, double* jacobian_values) {
                        for (Eigen::Index j = 0; j < in; ++j) z(j) = static_cast<Scalar>(z_values[j]);
                        net.forward_and_jacobian(z, y, J, ws);
                        for (Eigen::Index i = 0; i < out; ++i) {
                          y_values[i] = static_cast<double>(y(i));
                          for (Eigen::Index j = 0; j < in; ++j) {
                            jacobian_values[i * in + j] = static_cast<double>(J(i, j));
                          }
                        }
                      });
    return net;
  }

  Workspace make_workspace() const { return Workspace(*this); }

  // ---- evaluation (real time with a Workspace) ----------------------------------------------
  // z must hold input_size() entries, y output_size(), J output_size() x input_size()
  // (checked by eigen_assert in debug builds). Pass contiguous storage: a Ref to an
  // expression would have to allocate a copy.

  void forward(const Eigen::Ref<const Vector>& z, Eigen::Ref<Vector> y, Workspace& ws) const noexcept {
    eigen_assert(z.size() == input_size() && y.size() == output_size());
    detail::propagate_hidden<false>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::apply_output_form(output_form_, input_size(), output_size(), z.data(), ws.plain_output(), y.data());
  }

  void jacobian(const Eigen::Ref<const Vector>& z, Eigen::Ref<Matrix> J, Workspace& ws) const noexcept {
    eigen_assert(z.size() == input_size() && J.rows() == output_size() && J.cols() == input_size());
    detail::propagate_hidden<true>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian(*this, ws);
    store_jacobian(z, ws, J);
  }

  void forward_and_jacobian(const Eigen::Ref<const Vector>& z, Eigen::Ref<Vector> y, Eigen::Ref<Matrix> J,
                            Workspace& ws) const noexcept {
    eigen_assert(z.size() == input_size() && y.size() == output_size());
    eigen_assert(J.rows() == output_size() && J.cols() == input_size());
    detail::propagate_hidden<true>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian(*this, ws);
    detail::apply_output_form(output_form_, input_size(), output_size(), z.data(), ws.plain_output(), y.data());
    store_jacobian(z, ws, J);
  }

  void forward_and_jacobian_reverse(const Eigen::Ref<const Vector>& z, Eigen::Ref<Vector> y, Eigen::Ref<Matrix> J,
                                    Workspace& ws) const noexcept {
    eigen_assert(z.size() == input_size() && y.size() == output_size());
    eigen_assert(J.rows() == output_size() && J.cols() == input_size());
    detail::propagate_hidden<false>(*this, z.data(), ws);
    detail::compute_plain_output(*this, ws);
    detail::compute_plain_jacobian_reverse(*this, ws);
    detail::apply_output_form(output_form_, input_size(), output_size(), z.data(), ws.plain_output(), y.data());
    store_jacobian(z, ws, J);
  }

  // Convenience overloads. They allocate (the Workspace and the result): setup and tests only.
  Vector forward(const Eigen::Ref<const Vector>& z) const {
    Workspace ws(*this);
    Vector y(output_size());
    forward(z, y, ws);
    return y;
  }
  Matrix jacobian(const Eigen::Ref<const Vector>& z) const {
    Workspace ws(*this);
    Matrix J(output_size(), input_size());
    jacobian(z, J, ws);
    return J;
  }
  void forward_and_jacobian(const Eigen::Ref<const Vector>& z, Eigen::Ref<Vector> y, Eigen::Ref<Matrix> J) const {
    Workspace ws(*this);
    forward_and_jacobian(z, y, J, ws);
  }

  // ---- inspection -----------------------------------------------------------------------------

  const std::vector<int>& layer_sizes() const noexcept { return layer_sizes_; }
  int input_size() const noexcept { return layer_sizes_.empty() ? 0 : layer_sizes_.front(); }
  int output_size() const noexcept { return layer_sizes_.empty() ? 0 : layer_sizes_.back(); }
  int hidden_layers() const noexcept { return layer_sizes_.empty() ? 0 : static_cast<int>(layer_sizes_.size()) - 2; }
  int hidden_width(int l) const noexcept { return layer_sizes_[static_cast<std::size_t>(l) + 1]; }
  OutputForm output_form() const noexcept { return output_form_; }
  // Layer l = 0..hidden_layers() (the last is the output layer), column-major.
  const Matrix& weight(int l) const noexcept { return weights_[static_cast<std::size_t>(l)]; }
  const Vector& bias(int l) const noexcept { return biases_[static_cast<std::size_t>(l)]; }
  const Vector& input_offset() const noexcept { return input_offset_; }
  const Vector& input_scale() const noexcept { return input_scale_; }
  const Vector& output_offset() const noexcept { return output_offset_; }
  const Vector& output_scale() const noexcept { return output_scale_; }

  static constexpr const char* scalar_name() noexcept {
    return std::is_same<Scalar, float>::value ? "float" : std::is_same<Scalar, double>::value ? "double" : "long double";
  }

  // Raw column-major storage in the layout of detail/mlp_evaluation.hpp.
  const Scalar* weight_data(int l) const noexcept { return weights_[static_cast<std::size_t>(l)].data(); }
  const Scalar* bias_data(int l) const noexcept { return biases_[static_cast<std::size_t>(l)].data(); }
  const Scalar* scaled_input_weight_data() const noexcept { return scaled_input_weight_.data(); }
  const Scalar* input_offset_data() const noexcept { return input_offset_.data(); }
  const Scalar* input_scale_data() const noexcept { return input_scale_.data(); }
  const Scalar* output_offset_data() const noexcept { return output_offset_.data(); }
  const Scalar* output_scale_data() const noexcept { return output_scale_.data(); }

 private:
  Eigen::Index widest_hidden_layer() const noexcept {
    Eigen::Index widest = 0;
    for (int l = 0; l < hidden_layers(); ++l) widest = hidden_width(l) > widest ? hidden_width(l) : widest;
    return widest;
  }

  void store_jacobian(const Eigen::Ref<const Vector>& z, Workspace& ws, Eigen::Ref<Matrix> J) const noexcept {
    detail::apply_output_form_jacobian(output_form_, input_size(), output_size(), z.data(), ws.plain_output(),
                                       ws.plain_jacobian(), J.data(), J.outerStride());
  }

  std::vector<int> layer_sizes_;
  std::vector<Matrix> weights_;
  std::vector<Vector> biases_;
  Matrix scaled_input_weight_;  // weights_[0] diag(input_scale_)
  Vector input_offset_;
  Vector input_scale_;
  Vector output_offset_;
  Vector output_scale_;
  OutputForm output_form_ = OutputForm::kPlain;
};

}  // namespace pinnpid
