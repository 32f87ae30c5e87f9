// Shared by the MLP tests: deterministic random networks and an independent, deliberately
// naive long-double reference of the model (scalar loops straight from the formulas of
// models/FORMAT.md), which also fills the test vectors of the random networks.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "pinnpid/mlp_weights.hpp"

namespace pinnpid {
namespace test {

using LongVector = std::vector<long double>;

// y(z) of the model, in long double.
inline LongVector reference_forward(const MlpWeights& w, const std::vector<double>& z) {
  const std::size_t in = z.size();
  LongVector h(in);
  for (std::size_t j = 0; j < in; ++j) {
    h[j] = (static_cast<long double>(z[j]) - w.input_offset[j]) * static_cast<long double>(w.input_scale[j]);
  }
  for (std::size_t l = 0; l < w.weights.size(); ++l) {
    const auto rows = static_cast<std::size_t>(w.layer_sizes[l + 1]);
    const auto cols = static_cast<std::size_t>(w.layer_sizes[l]);
    LongVector next(rows);
    for (std::size_t i = 0; i < rows; ++i) {
      long double sum = w.biases[l][i];
      for (std::size_t j = 0; j < cols; ++j) sum += static_cast<long double>(w.weights[l][i * cols + j]) * h[j];
      next[i] = l + 1 < w.weights.size() ? std::tanh(sum) : sum;
    }
    h = next;
  }
  const std::size_t out = h.size();
  LongVector y(out);
  for (std::size_t i = 0; i < out; ++i) {
    const long double plain = h[i] * static_cast<long double>(w.output_scale[i]) + w.output_offset[i];
    y[i] = w.output_form == OutputForm::kInitialStateResidual ? z[1 + i] + z[0] * plain : plain;
  }
  return y;
}

// dy/dz, row-major Out x In, in long double (forward mode on the scalar formulas).
inline LongVector reference_jacobian(const MlpWeights& w, const std::vector<double>& z) {
  const std::size_t in = z.size();
  LongVector h(in), tangent(in * in, 0.0L);  // tangent: rows = current layer, cols = inputs
  for (std::size_t j = 0; j < in; ++j) {
    h[j] = (static_cast<long double>(z[j]) - w.input_offset[j]) * static_cast<long double>(w.input_scale[j]);
    tangent[j * in + j] = w.input_scale[j];
  }
  for (std::size_t l = 0; l < w.weights.size(); ++l) {
    const auto rows = static_cast<std::size_t>(w.layer_sizes[l + 1]);
    const auto cols = static_cast<std::size_t>(w.layer_sizes[l]);
    const bool hidden = l + 1 < w.weights.size();
    LongVector next(rows), next_tangent(rows * in);
    for (std::size_t i = 0; i < rows; ++i) {
      long double sum = w.biases[l][i];
      for (std::size_t j = 0; j < cols; ++j) sum += static_cast<long double>(w.weights[l][i * cols + j]) * h[j];
      next[i] = hidden ? std::tanh(sum) : sum;
      const long double slope = hidden ? 1.0L - next[i] * next[i] : 1.0L;
      for (std::size_t k = 0; k < in; ++k) {
        long double d = 0.0L;
        for (std::size_t j = 0; j < cols; ++j) {
          d += static_cast<long double>(w.weights[l][i * cols + j]) * tangent[j * in + k];
        }
        next_tangent[i * in + k] = slope * d;
      }
    }
    h = next;
    tangent = next_tangent;
  }
  const std::size_t out = h.size();
  LongVector J(out * in);
  for (std::size_t i = 0; i < out; ++i) {
    const long double plain = h[i] * static_cast<long double>(w.output_scale[i]) + w.output_offset[i];
    for (std::size_t k = 0; k < in; ++k) {
      const long double d_plain = tangent[i * in + k] * static_cast<long double>(w.output_scale[i]);
      if (w.output_form == OutputForm::kInitialStateResidual) {
        J[i * in + k] = z[0] * d_plain + (k == 0 ? plain : 0.0L) + (k == 1 + i ? 1.0L : 0.0L);
      } else {
        J[i * in + k] = d_plain;
      }
    }
  }
  return J;
}

// A point inside the trained range: t in [0, t_max], state and input in their boxes.
inline std::vector<double> random_input(const MlpWeights& w, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<double> z;
  z.push_back(w.t_max * unit(rng));
  for (std::size_t i = 0; i < w.state_lower.size(); ++i) {
    z.push_back(w.state_lower[i] + (w.state_upper[i] - w.state_lower[i]) * unit(rng));
  }
  for (std::size_t i = 0; i < w.input_lower.size(); ++i) {
    z.push_back(w.input_lower[i] + (w.input_upper[i] - w.input_lower[i]) * unit(rng));
  }
  return z;
}

// Test vector entries from the long-double reference at `count` random points.
inline void fill_test_vector(MlpWeights& w, int count, std::mt19937_64& rng) {
  w.test_vector.clear();
  for (int k = 0; k < count; ++k) {
    MlpTestSample sample;
    sample.input = random_input(w, rng);
    for (const long double v : reference_forward(w, sample.input)) sample.output.push_back(static_cast<double>(v));
    for (const long double v : reference_jacobian(w, sample.input)) sample.jacobian.push_back(static_cast<double>(v));
    w.test_vector.push_back(sample);
  }
}

// A random network z = [t, x (Out entries), u] -> x with non-trivial input and output scaling,
// weights large enough that the tanh layers are non-linear, and a reference test vector.
inline MlpWeights random_weights(const std::vector<int>& layer_sizes, OutputForm form, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  MlpWeights w;
  w.layer_sizes = layer_sizes;
  w.output_form = form;
  w.plant = "random";
  w.description = "random test network, seed " + std::to_string(seed);
  w.dt = 0.2;
  w.t_max = 0.25;
  for (std::size_t l = 0; l + 1 < layer_sizes.size(); ++l) {
    const auto rows = static_cast<std::size_t>(layer_sizes[l + 1]);
    const auto cols = static_cast<std::size_t>(layer_sizes[l]);
    std::vector<double> weight(rows * cols), bias(rows);
    for (double& v : weight) v = normal(rng) * 1.5 / std::sqrt(static_cast<double>(cols));
    for (double& v : bias) v = 0.3 * normal(rng);
    w.weights.push_back(weight);
    w.biases.push_back(bias);
  }
  const int in = layer_sizes.front();
  const int out = layer_sizes.back();
  for (int i = 0; i < out; ++i) {
    const double half_width = 0.5 + 2.5 * unit(rng);
    w.state_lower.push_back(-half_width + 0.3 * normal(rng));
    w.state_upper.push_back(w.state_lower.back() + 2.0 * half_width);
  }
  for (int i = 0; i < in - 1 - out; ++i) {
    const double half_width = 0.2 + unit(rng);
    w.input_lower.push_back(-half_width);
    w.input_upper.push_back(half_width);
  }
  // Map the box onto [-1, 1] as training does, then perturb so no scale or offset is special.
  std::vector<double> lower{0.0}, upper{w.t_max};
  lower.insert(lower.end(), w.state_lower.begin(), w.state_lower.end());
  lower.insert(lower.end(), w.input_lower.begin(), w.input_lower.end());
  upper.insert(upper.end(), w.state_upper.begin(), w.state_upper.end());
  upper.insert(upper.end(), w.input_upper.begin(), w.input_upper.end());
  for (int j = 0; j < in; ++j) {
    w.input_offset.push_back(0.5 * (lower[j] + upper[j]) + 0.05 * normal(rng));
    w.input_scale.push_back(2.0 / (upper[j] - lower[j]) * (0.8 + 0.4 * unit(rng)));
  }
  for (int i = 0; i < out; ++i) {
    w.output_offset.push_back(0.5 * normal(rng));
    w.output_scale.push_back(0.5 + 9.5 * unit(rng));
  }
  fill_test_vector(w, 4, rng);
  return w;
}

inline std::vector<int> manipulator_sizes() { return {7, 64, 64, 64, 64, 4}; }
inline std::vector<int> msd_sizes() { return {4, 32, 32, 32, 2}; }

template <typename T>
bool same_bits(const T& a, const T& b) {
  const auto bytes = sizeof(*a.data()) * static_cast<std::size_t>(a.size());
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), bytes) == 0;
}

}  // namespace test
}  // namespace pinnpid
