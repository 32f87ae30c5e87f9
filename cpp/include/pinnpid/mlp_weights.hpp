// MlpWeights: the setup-time, runtime-sized description of a trained MLP (weights, scaling,
// output form, training metadata and a test vector), as read from a weight file, and the
// checks every conversion into an evaluable network goes through. Uses the heap and throws;
// never used on the real-time path.
#pragma once

#include "pinnpid/mlp_common.hpp"

#if !PINNPID_HAS_SETUP_API
#error "pinnpid/mlp_weights.hpp needs exceptions; without them use Mlp::assign_parameters"
#endif

#include <cstddef>
#include <cstdio>
#include <string>
#include <vector>

#include "pinnpid/detail/weight_checks.hpp"
#include "pinnpid/weight_file_error.hpp"

namespace pinnpid {

// One reference evaluation: the loader evaluates `input` and compares with the rest.
struct MlpTestSample {
  std::vector<double> input;     // z, In entries
  std::vector<double> output;    // y(z), Out entries
  std::vector<double> jacobian;  // dy/dz, Out x In, row-major: jacobian[i * In + j] = dy_i/dz_j
};

// The whole content of a weight file. Model semantics (identical in Mlp and DynamicMlp):
//   s = (z - input_offset) .* input_scale
//   h_1 = tanh(W_0 s + b_0), h_{l+1} = tanh(W_l h_l + b_l)        (hidden layers)
//   n = W_L h_L + b_L                                             (linear output layer)
//   y_plain = n .* output_scale + output_offset
//   y = y_plain (kPlain)  or  y = z[1 : 1+Out] + z[0] * y_plain (kInitialStateResidual)
struct MlpWeights {
  // Widths from input to output: {In, hidden_1, ..., hidden_L, Out}; at least one hidden layer.
  std::vector<int> layer_sizes;
  // weights[l]: layer_sizes[l+1] x layer_sizes[l], row-major (row i = output neuron i, like
  // torch.nn.Linear.weight); biases[l]: layer_sizes[l+1] entries. The last layer is the output.
  std::vector<std::vector<double>> weights;
  std::vector<std::vector<double>> biases;
  std::vector<double> input_offset;   // In entries
  std::vector<double> input_scale;    // In entries
  std::vector<double> output_offset;  // Out entries
  std::vector<double> output_scale;   // Out entries
  OutputForm output_form = OutputForm::kPlain;
  std::string activation = "tanh";  // the only one supported

  // Training metadata. The plant name is one token without white space ("msd", "manipulator").
  std::string plant;
  double dt = 0.0;     // control interval dT [s]
  double t_max = 0.0;  // end of the trained time range, dT + eps [s]
  // Boxes the model was trained on; z = [t, x, u], so when given, 1 + nx + nu = In.
  std::vector<double> state_lower, state_upper;
  std::vector<double> input_lower, input_upper;
  std::string trained_scalar = "float64";  // "float32" or "float64": the training precision
  std::string description;                 // free text, one line

  std::vector<MlpTestSample> test_vector;  // at least one sample

  int input_size() const { return layer_sizes.empty() ? 0 : layer_sizes.front(); }
  int output_size() const { return layer_sizes.empty() ? 0 : layer_sizes.back(); }
  int hidden_layers() const { return layer_sizes.size() < 2 ? 0 : static_cast<int>(layer_sizes.size()) - 2; }
};

// Throws WeightFileError unless `w` is a complete, consistent, finite tanh MLP description:
// kUnsupportedActivation, kNonFiniteWeight (any weight, bias, offset, scale) or kMalformed
// (everything else: sizes, metadata, boxes, test vector shape or non-finite reference values).
inline void validate_weights(const MlpWeights& w) {
  using detail::require_size;
  using Code = WeightFileErrorCode;
  if (w.activation != "tanh") {
    throw WeightFileError(Code::kUnsupportedActivation,
                          "activation '" + w.activation + "' is not supported (only 'tanh')");
  }
  if (w.layer_sizes.size() < 3) {
    throw WeightFileError(Code::kMalformed, "layer sizes " + detail::join_sizes(w.layer_sizes) +
                                                " need an input, at least one hidden layer and an output");
  }
  for (std::size_t i = 0; i < w.layer_sizes.size(); ++i) {
    if (w.layer_sizes[i] < 1) {
      throw WeightFileError(Code::kMalformed, "layer size " + std::to_string(i) + " is " +
                                                  std::to_string(w.layer_sizes[i]) + ", must be >= 1");
    }
  }
  const std::size_t layer_count = w.layer_sizes.size() - 1;
  if (w.weights.size() != layer_count || w.biases.size() != layer_count) {
    throw WeightFileError(Code::kMalformed, "layer sizes " + detail::join_sizes(w.layer_sizes) + " need " +
                                                std::to_string(layer_count) + " weight matrices and bias vectors, got " +
                                                std::to_string(w.weights.size()) + " and " +
                                                std::to_string(w.biases.size()));
  }
  for (std::size_t l = 0; l < layer_count; ++l) {
    const auto rows = static_cast<std::size_t>(w.layer_sizes[l + 1]);
    const auto cols = static_cast<std::size_t>(w.layer_sizes[l]);
    const std::string name = "layer " + std::to_string(l);
    require_size(w.weights[l], rows * cols, name + " weight");
    require_size(w.biases[l], rows, name + " bias");
    detail::require_finite_parameters(w.weights[l], name + " weight");
    detail::require_finite_parameters(w.biases[l], name + " bias");
  }
  const auto in = static_cast<std::size_t>(w.input_size());
  const auto out = static_cast<std::size_t>(w.output_size());
  require_size(w.input_offset, in, "input_offset");
  require_size(w.input_scale, in, "input_scale");
  require_size(w.output_offset, out, "output_offset");
  require_size(w.output_scale, out, "output_scale");
  detail::require_finite_parameters(w.input_offset, "input_offset");
  detail::require_finite_parameters(w.input_scale, "input_scale");
  detail::require_finite_parameters(w.output_offset, "output_offset");
  detail::require_finite_parameters(w.output_scale, "output_scale");
  if (w.output_form == OutputForm::kInitialStateResidual && in < 1 + out) {
    throw WeightFileError(Code::kMalformed, "output form initial_state_residual needs input size >= 1 + output size (" +
                                                std::to_string(1 + out) + "), got " + std::to_string(in));
  }
  if (w.output_form != OutputForm::kPlain && w.output_form != OutputForm::kInitialStateResidual) {
    throw WeightFileError(Code::kMalformed, "unknown output form " + std::to_string(static_cast<int>(w.output_form)));
  }
  if (!detail::is_token(w.plant)) {
    throw WeightFileError(Code::kMalformed, "plant name '" + w.plant + "' must be one non-empty word");
  }
  if (w.trained_scalar != "float32" && w.trained_scalar != "float64") {
    throw WeightFileError(Code::kMalformed,
                          "trained_scalar '" + w.trained_scalar + "' must be 'float32' or 'float64'");
  }
  if (w.description.find_first_of("\r\n") != std::string::npos) {
    throw WeightFileError(Code::kMalformed, "description must be a single line");
  }
  detail::require_finite(w.dt, "dt");
  detail::require_finite(w.t_max, "t_max");
  if (!(w.dt >= 0.0 && w.t_max >= w.dt)) {
    throw WeightFileError(Code::kMalformed, "need 0 <= dt <= t_max, got dt " + detail::number(w.dt) + ", t_max " +
                                                detail::number(w.t_max));
  }
  detail::require_box(w.state_lower, w.state_upper, "state");
  detail::require_box(w.input_lower, w.input_upper, "input");
  const std::size_t boxed = w.state_lower.size() + w.input_lower.size();
  if (boxed > 0 && 1 + boxed != in) {
    throw WeightFileError(Code::kMalformed, "state box (" + std::to_string(w.state_lower.size()) +
                                                ") and input box (" + std::to_string(w.input_lower.size()) +
                                                ") plus time must cover the " + std::to_string(in) + " inputs");
  }
  if (w.test_vector.empty()) {
    throw WeightFileError(Code::kMalformed, "the test vector must hold at least one sample");
  }
  for (std::size_t k = 0; k < w.test_vector.size(); ++k) {
    const MlpTestSample& sample = w.test_vector[k];
    const std::string name = "test sample " + std::to_string(k);
    require_size(sample.input, in, name + " input");
    require_size(sample.output, out, name + " output");
    require_size(sample.jacobian, out * in, name + " jacobian");
    for (const auto* values : {&sample.input, &sample.output, &sample.jacobian}) {
      for (std::size_t i = 0; i < values->size(); ++i) {
        detail::require_finite((*values)[i], name + " value " + std::to_string(i));
      }
    }
  }
}

// The network's parameters as one array in the order Mlp::assign_parameters and the generated
// headers use: for each layer l = 0..L (hidden layers, then the output layer), W_l row-major,
// then b_l.
inline std::vector<double> flat_parameters(const MlpWeights& w) {
  std::vector<double> flat;
  for (std::size_t l = 0; l < w.weights.size(); ++l) {
    flat.insert(flat.end(), w.weights[l].begin(), w.weights[l].end());
    flat.insert(flat.end(), w.biases[l].begin(), w.biases[l].end());
  }
  return flat;
}

// Throws kSizeMismatch unless the layer sizes are exactly `expected`; `network` names the
// target type in the message.
inline void require_layer_sizes(const MlpWeights& w, const std::vector<int>& expected, const std::string& network) {
  if (w.layer_sizes != expected) {
    throw WeightFileError(WeightFileErrorCode::kSizeMismatch,
                          network + " expects layer sizes " + detail::join_sizes(expected) +
                              ", the weights have " + detail::join_sizes(w.layer_sizes));
  }
}

// Evaluates every test sample with `evaluate(const double* z, double* y, double* jacobian_row_major)`
// and throws kTestVectorFailed, naming the worst entry, if the largest test_vector_entry_error
// exceeds `tolerance`.
template <typename Evaluate>
void check_test_vector(const MlpWeights& w, double tolerance, const char* scalar_name, Evaluate&& evaluate) {
  const auto in = static_cast<std::size_t>(w.input_size());
  const auto out = static_cast<std::size_t>(w.output_size());
  std::vector<double> y(out), jacobian(out * in);
  double worst = 0.0;
  std::string worst_entry;
  for (std::size_t k = 0; k < w.test_vector.size(); ++k) {
    const MlpTestSample& sample = w.test_vector[k];
    evaluate(sample.input.data(), y.data(), jacobian.data());
    auto consider = [&](double got, double expected, const std::string& entry) {
      const double error = test_vector_entry_error(got, expected);
      if (error > worst || worst_entry.empty()) {
        worst = error;
        worst_entry = "sample " + std::to_string(k) + " " + entry + ": got " + detail::number(got) +
                      ", expected " + detail::number(expected);
      }
    };
    for (std::size_t i = 0; i < out; ++i) consider(y[i], sample.output[i], "output[" + std::to_string(i) + "]");
    for (std::size_t i = 0; i < out; ++i) {
      for (std::size_t j = 0; j < in; ++j) {
        consider(jacobian[i * in + j], sample.jacobian[i * in + j],
                 "jacobian[" + std::to_string(i) + "][" + std::to_string(j) + "]");
      }
    }
  }
  if (!(worst <= tolerance)) {
    char numbers[96];
    std::snprintf(numbers, sizeof numbers, "max error %.3e exceeds the %s tolerance %.1e", worst, scalar_name,
                  tolerance);
    throw WeightFileError(WeightFileErrorCode::kTestVectorFailed, std::string(numbers) + " (worst: " + worst_entry + ")");
  }
}

}  // namespace pinnpid
