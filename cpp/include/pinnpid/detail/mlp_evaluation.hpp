// The one implementation of MLP evaluation, shared by the fixed-size Mlp and the runtime-sized
// DynamicMlp. Both classes only own storage and expose it through the accessors below; running
// the same code on the same numbers makes their results bit-identical by construction (Eigen's
// fixed-size product selection would otherwise pick coefficient-based products for some layers
// and GEMV for others, with different rounding).
//
// Net provides (matrices column-major with leading dimension = rows):
//   Scalar, input_size(), output_size(), hidden_layers(), hidden_width(l), l < hidden_layers()
//   weight_data(l), bias_data(l): layer l = 0..hidden_layers() (the last is the output layer);
//     weight_data(l) has hidden_width(l) (or output_size()) rows and hidden_width(l-1) (or
//     input_size()) columns
//   scaled_input_weight_data(): weight_data(0) diag(input_scale)
//   input_offset_data(), input_scale_data(), output_offset_data(), output_scale_data()
// Workspace provides pointers into buffers sized for the net:
//   scaled_input(), activation(l), derivative(), tangent(slot) with slot 0/1 and stride
//   tangent_stride() (>= every width), adjoint(slot) with stride adjoint_stride(),
//   plain_output(), plain_jacobian() (output_size() x input_size()).
// The vector-Jacobian product reads a trace of one evaluation instead: the hidden activations
// (layer l at activations + l * stride) and the plain output.
#pragma once

#include <Eigen/Core>

#include "pinnpid/detail/fused_multiply_add.hpp"
#include "pinnpid/detail/scaled_product.hpp"
#include "pinnpid/detail/tanh.hpp"
#include "pinnpid/mlp_common.hpp"

namespace pinnpid {
namespace detail {

template <typename Scalar>
using VectorMap = Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
template <typename Scalar>
using ConstVectorMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>;
template <typename Scalar>
using MatrixMap = Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>, 0, Eigen::OuterStride<>>;
template <typename Scalar>
using ConstMatrixMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>, 0, Eigen::OuterStride<>>;

// The In- and Out-sized steps on caller-owned vectors are plain loops: a dozen entries, and
// GCC 12 reports false -Warray-bounds on Eigen's runtime-size packet loops over such small
// fixed-size objects once everything is inlined.
template <typename Scalar>
void scale_input(Eigen::Index inputs, const Scalar* z, const Scalar* offset, const Scalar* scale,
                 Scalar* scaled) noexcept {
  for (Eigen::Index j = 0; j < inputs; ++j) scaled[j] = (z[j] - offset[j]) * scale[j];
}

// Hidden layers, and with WithTangent the tangents T_l = d h_l / d z (forward mode):
// T_0 = diag(1 - h_0^2) W_0 diag(input_scale), T_l = diag(1 - h_l^2) W_l T_{l-1}.
template <bool WithTangent, typename Net, typename Workspace, typename Scalar>
void propagate_hidden(const Net& net, const Scalar* z, Workspace& ws) noexcept {
  const Eigen::Index inputs = net.input_size();
  scale_input(inputs, z, net.input_offset_data(), net.input_scale_data(), ws.scaled_input());
  const Scalar* previous = ws.scaled_input();
  Eigen::Index previous_width = inputs;
  const Eigen::Index stride = ws.tangent_stride();
  for (int l = 0; l < net.hidden_layers(); ++l) {
    const Eigen::Index width = net.hidden_width(l);
    Scalar* activation = ws.activation(l);
    VectorMap<Scalar> h(activation, width);
    h = ConstVectorMap<Scalar>(net.bias_data(l), width);
    h.noalias() += ConstMatrixMap<Scalar>(net.weight_data(l), width, previous_width, Eigen::OuterStride<>(width)) *
                   ConstVectorMap<Scalar>(previous, previous_width);
    tanh_in_place(activation, width);
    if (WithTangent) {
      tanh_derivative(activation, ws.derivative(), width);
      Scalar* tangent = ws.tangent(l & 1);
      if (l == 0) {
        MatrixMap<Scalar>(tangent, width, inputs, Eigen::OuterStride<>(stride)).noalias() =
            ConstVectorMap<Scalar>(ws.derivative(), width).asDiagonal() *
            ConstMatrixMap<Scalar>(net.scaled_input_weight_data(), width, inputs, Eigen::OuterStride<>(width));
      } else {
        // Right after the forward step, so W_l is still in L1.
        scaled_product<Scalar>(width, inputs, previous_width, net.weight_data(l), width, ws.tangent((l - 1) & 1), stride,
                               ws.derivative(), tangent, stride);
      }
    }
    previous = activation;
    previous_width = width;
  }
}

// y_plain = (W_out h_L + b_out) .* output_scale + output_offset.
template <typename Net, typename Workspace>
void compute_plain_output(const Net& net, Workspace& ws) noexcept {
  using Scalar = typename Net::Scalar;
  const int last = net.hidden_layers();
  const Eigen::Index outputs = net.output_size();
  const Eigen::Index width = net.hidden_width(last - 1);
  Scalar* plain = ws.plain_output();
  const Scalar* bias = net.bias_data(last);
  for (Eigen::Index i = 0; i < outputs; ++i) plain[i] = bias[i];
  VectorMap<Scalar>(plain, outputs).noalias() +=
      ConstMatrixMap<Scalar>(net.weight_data(last), outputs, width, Eigen::OuterStride<>(outputs)) *
      ConstVectorMap<Scalar>(ws.activation(last - 1), width);
  const Scalar* scale = net.output_scale_data();
  const Scalar* offset = net.output_offset_data();
  for (Eigen::Index i = 0; i < outputs; ++i) plain[i] = multiply_add(plain[i], scale[i], offset[i]);
}

// d y_plain / dz = diag(output_scale) W_out T_L.
template <typename Net, typename Workspace>
void compute_plain_jacobian(const Net& net, Workspace& ws) noexcept {
  using Scalar = typename Net::Scalar;
  const int last = net.hidden_layers();
  const Eigen::Index outputs = net.output_size();
  scaled_product<Scalar>(outputs, net.input_size(), net.hidden_width(last - 1), net.weight_data(last), outputs,
                         ws.tangent((last - 1) & 1), ws.tangent_stride(), net.output_scale_data(), ws.plain_jacobian(),
                         outputs);
}

// Reverse mode: the transposed adjoint A_l^T = d y_plain / d h_l (width(l) x Out) runs from the
// output back to the input, A_L^T = diag(1 - h_L^2) W_out^T diag(output_scale),
// A_{l-1}^T = diag(1 - h_{l-1}^2) W_l^T A_l^T, d y_plain / dz = (W_0 diag(input_scale))^T A_0^T.
// Needs propagate_hidden first.
template <typename Net, typename Workspace>
void compute_plain_jacobian_reverse(const Net& net, Workspace& ws) noexcept {
  using Scalar = typename Net::Scalar;
  const int last = net.hidden_layers();
  const Eigen::Index outputs = net.output_size();
  const Eigen::Index stride = ws.adjoint_stride();
  Eigen::Index width = net.hidden_width(last - 1);
  {
    tanh_derivative(ws.activation(last - 1), ws.derivative(), width);
    MatrixMap<Scalar>(ws.adjoint(0), width, outputs, Eigen::OuterStride<>(stride)).noalias() =
        ConstVectorMap<Scalar>(ws.derivative(), width).asDiagonal() *
        ConstMatrixMap<Scalar>(net.weight_data(last), outputs, width, Eigen::OuterStride<>(outputs)).transpose() *
        ConstVectorMap<Scalar>(net.output_scale_data(), outputs).asDiagonal();
  }
  int slot = 0;
  for (int l = last - 1; l >= 1; --l) {
    const Eigen::Index previous_width = net.hidden_width(l - 1);
    tanh_derivative(ws.activation(l - 1), ws.derivative(), previous_width);
    scaled_transposed_product<Scalar>(previous_width, outputs, width, net.weight_data(l), width, ws.adjoint(slot), stride,
                                      ws.derivative(), ws.adjoint(1 - slot), 1, stride);
    slot = 1 - slot;
    width = previous_width;
  }
  // The In x Out product is the transposed Jacobian: store element (i, j) at J(j, i).
  scaled_transposed_product<Scalar>(net.input_size(), outputs, width, net.scaled_input_weight_data(), width,
                                    ws.adjoint(slot), stride, nullptr, ws.plain_jacobian(), outputs, 1);
}

// gz = (d y / d z)^T gy at the evaluation whose hidden activations (layer l at activations + l
// * stride) and plain output are given: one backward pass, a = W_out^T (g .* output_scale),
// a <- W_l^T (a .* (1 - h_l^2)) down the layers, gz = (W_0 diag(input_scale))^T a, plus the
// output form's terms. MaxWidth and MaxOut bound the widths (stack scratch). For runtime
// widths (CapacityMlp): the fixed-size Mlp keeps its own, whose fixed-size coefficient-wise
// products are faster at its sizes (the ratio and its command: docs/cpp-api.md, "Speed"), and
// equal to rounding.
template <int MaxWidth, int MaxOut, typename Net, typename Scalar>
void vector_jacobian_product(const Net& net, const Scalar* z, const Scalar* activations, Eigen::Index stride,
                             const Scalar* plain, const Scalar* gy, Scalar* gz) noexcept {
  const int last = net.hidden_layers();
  const Eigen::Index inputs = net.input_size();
  const Eigen::Index outputs = net.output_size();
  const bool residual = net.output_form() == OutputForm::kInitialStateResidual && inputs >= 1 + outputs;
  Scalar g_plain[MaxOut];
  const Scalar* scale = net.output_scale_data();
  for (Eigen::Index i = 0; i < outputs; ++i) g_plain[i] = (residual ? z[0] * gy[i] : gy[i]) * scale[i];
  Scalar buffer[2][MaxWidth];
  int slot = 0;
  Eigen::Index width = net.hidden_width(last - 1);
  VectorMap<Scalar>(buffer[slot], width).noalias() =
      ConstMatrixMap<Scalar>(net.weight_data(last), outputs, width, Eigen::OuterStride<>(outputs)).transpose() *
      ConstVectorMap<Scalar>(g_plain, outputs);
  for (int l = last - 1; l >= 0; --l) {
    Scalar* a = buffer[slot];
    const Scalar* h = activations + l * stride;
    for (Eigen::Index k = 0; k < width; ++k) a[k] *= Scalar(1) - h[k] * h[k];  // through tanh
    if (l == 0) break;
    const Eigen::Index previous_width = net.hidden_width(l - 1);
    VectorMap<Scalar>(buffer[1 - slot], previous_width).noalias() =
        ConstMatrixMap<Scalar>(net.weight_data(l), width, previous_width, Eigen::OuterStride<>(width)).transpose() *
        ConstVectorMap<Scalar>(a, width);
    slot = 1 - slot;
    width = previous_width;
  }
  VectorMap<Scalar>(gz, inputs).noalias() =
      ConstMatrixMap<Scalar>(net.scaled_input_weight_data(), width, inputs, Eigen::OuterStride<>(width)).transpose() *
      ConstVectorMap<Scalar>(buffer[slot], width);
  if (residual) {
    Scalar dot = Scalar(0);
    for (Eigen::Index i = 0; i < outputs; ++i) dot += plain[i] * gy[i];
    gz[0] += dot;
    for (Eigen::Index i = 0; i < outputs; ++i) gz[1 + i] += gy[i];
  }
}

// y = y_plain, or y = x0 + t y_plain with z = [t, x0, ...].
template <typename Scalar>
void apply_output_form(OutputForm form, Eigen::Index inputs, Eigen::Index outputs, const Scalar* z,
                       const Scalar* plain, Scalar* y) noexcept {
  if (form == OutputForm::kInitialStateResidual && inputs >= 1 + outputs) {
    for (Eigen::Index i = 0; i < outputs; ++i) y[i] = multiply_add(z[0], plain[i], z[1 + i]);
  } else {
    for (Eigen::Index i = 0; i < outputs; ++i) y[i] = plain[i];
  }
}

// d/dz [x0 + t y_plain] = t d y_plain / dz + [y_plain | I | 0]; J is outputs x inputs with
// leading dimension `ldj`.
template <typename Scalar>
void apply_output_form_jacobian(OutputForm form, Eigen::Index inputs, Eigen::Index outputs, const Scalar* z,
                                const Scalar* plain, const Scalar* plain_jacobian, Scalar* J,
                                Eigen::Index ldj) noexcept {
  if (!(form == OutputForm::kInitialStateResidual && inputs >= 1 + outputs)) {
    for (Eigen::Index j = 0; j < inputs; ++j) {
      for (Eigen::Index i = 0; i < outputs; ++i) J[i + j * ldj] = plain_jacobian[i + j * outputs];
    }
    return;
  }
  for (Eigen::Index j = 0; j < inputs; ++j) {
    for (Eigen::Index i = 0; i < outputs; ++i) {
      const Scalar addend = (j == 0 ? plain[i] : Scalar(0)) + (j == 1 + i ? Scalar(1) : Scalar(0));
      J[i + j * ldj] = multiply_add(z[0], plain_jacobian[i + j * outputs], addend);
    }
  }
}

}  // namespace detail
}  // namespace pinnpid
