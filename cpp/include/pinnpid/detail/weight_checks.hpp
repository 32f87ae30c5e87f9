// The checks validate_weights (mlp_weights.hpp) is made of, each throwing a WeightFileError that
// names the field, and the number format of their messages.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdio>
#include <string>
#include <vector>

#include "pinnpid/weight_file_error.hpp"

namespace pinnpid::detail {

// Numbers in messages: enough digits to see what went wrong, unlike std::to_string's %f.
inline std::string number(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.10g", value);
  return text;
}

inline std::string join_sizes(const std::vector<int>& sizes) {
  std::string text;
  for (std::size_t i = 0; i < sizes.size(); ++i) {
    if (i > 0) text += '-';
    text += std::to_string(sizes[i]);
  }
  return text.empty() ? "(none)" : text;
}

inline void require_size(const std::vector<double>& values, std::size_t expected, const std::string& field) {
  if (values.size() != expected) {
    throw WeightFileError(WeightFileErrorCode::kMalformed, field + " has " + std::to_string(values.size()) +
                                                               " entries, expected " + std::to_string(expected));
  }
}

inline void require_finite_parameters(const std::vector<double>& values, const std::string& field) {
  for (std::size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) {
      throw WeightFileError(WeightFileErrorCode::kNonFiniteWeight,
                            field + "[" + std::to_string(i) + "] is " + number(values[i]));
    }
  }
}

inline void require_finite(double value, const std::string& field) {
  if (!std::isfinite(value)) {
    throw WeightFileError(WeightFileErrorCode::kMalformed, field + " is " + number(value));
  }
}

inline void require_box(const std::vector<double>& lower, const std::vector<double>& upper, const std::string& name) {
  if (lower.size() != upper.size()) {
    throw WeightFileError(WeightFileErrorCode::kMalformed, name + "_lower has " + std::to_string(lower.size()) +
                                                               " entries but " + name + "_upper has " +
                                                               std::to_string(upper.size()));
  }
  for (std::size_t i = 0; i < lower.size(); ++i) {
    require_finite(lower[i], name + "_lower[" + std::to_string(i) + "]");
    require_finite(upper[i], name + "_upper[" + std::to_string(i) + "]");
    if (!(lower[i] <= upper[i])) {
      throw WeightFileError(WeightFileErrorCode::kMalformed,
                            name + " box is empty in entry " + std::to_string(i) + ": lower " +
                                number(lower[i]) + " > upper " + number(upper[i]));
    }
  }
}

inline bool is_token(const std::string& text) {
  if (text.empty()) return false;
  for (const char c : text) {
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f') return false;
  }
  return true;
}

}  // namespace pinnpid::detail
