// The pieces of the weight file's text (weight_file.hpp): numbers and vectors written so that
// they round-trip, the body parser that reports each defect with its line, and the rethrow that
// puts a file's name in front of a message.
#pragma once

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "pinnpid/mlp_weights.hpp"

namespace pinnpid::detail {

// A piece of the file for a message: quoted, control characters escaped, long text cut.
inline std::string quote(std::string_view text) {
  std::string quoted = "'";
  for (const char c : text.substr(0, 60)) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte < 0x20 || byte == 0x7f) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\x%02x", byte);
      quoted += escape;
    } else {
      quoted += c;
    }
  }
  if (text.size() > 60) quoted += "...";
  return quoted + "'";
}

// %.17g: enough digits for every double to read back bit-exactly, locale-independent.
inline void append_number(std::string& out, double value) {
  char text[32];
  const std::to_chars_result result =
      std::to_chars(text, text + sizeof text, value, std::chars_format::general, 17);
  out.append(text, result.ptr);
}

inline void append_vector(std::string& out, std::string_view key, const std::vector<double>& values) {
  out += key;
  out += ' ';
  out += std::to_string(values.size());
  for (const double value : values) {
    out += ' ';
    append_number(out, value);
  }
  out += '\n';
}

// rows x cols row-major values: a header line, then one line per row.
inline void append_matrix(std::string& out, const std::string& header, const std::vector<double>& values,
                          std::size_t rows, std::size_t cols) {
  out += header;
  out += ' ';
  out += std::to_string(rows);
  out += ' ';
  out += std::to_string(cols);
  out += '\n';
  for (std::size_t i = 0; i < rows; ++i) {
    for (std::size_t j = 0; j < cols; ++j) {
      if (j > 0) out += ' ';
      append_number(out, values[i * cols + j]);
    }
    out += '\n';
  }
}

inline const char* output_form_token(OutputForm form) {
  return form == OutputForm::kInitialStateResidual ? "initial_state_residual" : "plain";
}

// Walks the body lines (between the version and the checksum line) and reports every defect
// with its line number.
class BodyParser {
 public:
  BodyParser(std::string_view body, int first_line) : rest_(body), line_number_(first_line - 1) {}

  bool at_end() const { return rest_.empty(); }

  // The next line split at blanks; throws kMalformed if there is none.
  const std::vector<std::string_view>& next(const std::string& expected) {
    if (rest_.empty()) {
      fail("expected " + expected + ", but the content ends here (before the checksum line)");
    }
    const std::size_t end = rest_.find('\n');  // the body always ends with '\n'
    line_ = rest_.substr(0, end);
    rest_.remove_prefix(end + 1);
    ++line_number_;
    tokens_.clear();
    std::size_t i = 0;
    while (i < line_.size()) {
      while (i < line_.size() && (line_[i] == ' ' || line_[i] == '\t')) ++i;
      const std::size_t start = i;
      while (i < line_.size() && line_[i] != ' ' && line_[i] != '\t') ++i;
      if (i > start) tokens_.push_back(line_.substr(start, i - start));
    }
    return tokens_;
  }

  std::string_view line() const { return line_; }

  [[noreturn]] void fail(const std::string& what, WeightFileErrorCode code = WeightFileErrorCode::kMalformed) const {
    throw WeightFileError(code, "line " + std::to_string(line_number_) + ": " + what);
  }

  // Requires the line to start with the words of `key` (e.g. "layer 3 weight").
  void expect_key(const std::vector<std::string_view>& tokens, const std::vector<std::string>& key) const {
    std::string wanted;
    for (const auto& word : key) wanted += (wanted.empty() ? "" : " ") + word;
    bool matches = tokens.size() >= key.size();
    for (std::size_t i = 0; matches && i < key.size(); ++i) matches = tokens[i] == key[i];
    if (!matches) fail("expected '" + wanted + "', got " + quote(line_));
  }

  long long integer(std::string_view token, const std::string& field, long long min, long long max) const {
    long long value = 0;
    const auto result = std::from_chars(token.data(), token.data() + token.size(), value);
    if (result.ec != std::errc() || result.ptr != token.data() + token.size()) {
      fail(field + ": " + quote(token) + " is not an integer");
    }
    if (value < min || value > max) {
      fail(field + ": " + std::to_string(value) + " is outside [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    }
    return value;
  }

  // Parameters (weights, biases, scaling) must be finite (kNonFiniteWeight); other numbers
  // (metadata, boxes, test vector) too, reported as kMalformed.
  double number(std::string_view token, const std::string& field, bool is_parameter) const {
    double value = 0.0;
    const auto result = std::from_chars(token.data(), token.data() + token.size(), value);
    if (result.ec == std::errc::result_out_of_range) {
      fail(field + ": " + quote(token) + " is out of the double range");
    }
    if (result.ec != std::errc() || result.ptr != token.data() + token.size()) {
      fail(field + ": " + quote(token) + " is not a number");
    }
    if (!std::isfinite(value)) {
      fail(field + " is " + quote(token) + " (not finite)",
           is_parameter ? WeightFileErrorCode::kNonFiniteWeight : WeightFileErrorCode::kMalformed);
    }
    return value;
  }

  // "<key> <count> v..." with the count required to be `expected` unless expected < 0.
  std::vector<double> vector_line(const std::string& key, long long expected, bool is_parameter) {
    const auto& tokens = next("'" + key + "'");
    const std::vector<std::string> words = split(key);
    expect_key(tokens, words);
    if (tokens.size() < words.size() + 1) fail("'" + key + "' needs a count");
    const long long count = integer(tokens[words.size()], key + " count", 0, kMaxCount);
    if (expected >= 0 && count != expected) {
      fail(key + ": expected " + std::to_string(expected) + " values, the line declares " + std::to_string(count));
    }
    const std::size_t given = tokens.size() - words.size() - 1;
    if (given != static_cast<std::size_t>(count)) {
      fail(key + ": expected " + std::to_string(count) + " numbers, got " + std::to_string(given));
    }
    std::vector<double> values;
    values.reserve(given);
    for (std::size_t i = 0; i < given; ++i) {
      values.push_back(number(tokens[words.size() + 1 + i], key + "[" + std::to_string(i) + "]", is_parameter));
    }
    return values;
  }

  // "<key> <rows> <cols>" then rows lines of cols numbers, returned row-major.
  std::vector<double> matrix(const std::string& key, long long rows, long long cols, bool is_parameter) {
    const auto& tokens = next("'" + key + "'");
    const std::vector<std::string> words = split(key);
    expect_key(tokens, words);
    if (tokens.size() != words.size() + 2) fail("'" + key + "' needs exactly a row and a column count");
    const long long declared_rows = integer(tokens[words.size()], key + " rows", 0, kMaxCount);
    const long long declared_cols = integer(tokens[words.size() + 1], key + " columns", 0, kMaxCount);
    if (declared_rows != rows || declared_cols != cols) {
      fail(key + ": expected a " + std::to_string(rows) + " x " + std::to_string(cols) + " matrix, the line declares " +
           std::to_string(declared_rows) + " x " + std::to_string(declared_cols));
    }
    std::vector<double> values;
    for (long long i = 0; i < rows; ++i) {
      const std::string row_name = key + " row " + std::to_string(i);
      const auto& row = next(row_name);
      if (static_cast<long long>(row.size()) != cols) {
        fail(row_name + ": expected " + std::to_string(cols) + " numbers, got " + std::to_string(row.size()));
      }
      for (long long j = 0; j < cols; ++j) {
        const std::string field = key + "[" + std::to_string(i) + "][" + std::to_string(j) + "]";
        values.push_back(number(row[static_cast<std::size_t>(j)], field, is_parameter));
      }
    }
    return values;
  }

  // "<key> <one token>".
  std::string_view word_line(const std::string& key) {
    const auto& tokens = next("'" + key + "'");
    expect_key(tokens, {key});
    if (tokens.size() != 2) fail("'" + key + "' needs exactly one value, got " + quote(line_));
    return tokens[1];
  }

  double number_line(const std::string& key) { return number(word_line(key), key, false); }

  // Sizes and counts: far above any real network, low enough that a checksummed but absurd
  // header cannot make the reader allocate gigabytes.
  static constexpr long long kMaxCount = 1 << 20;

 private:
  static std::vector<std::string> split(const std::string& key) {
    std::vector<std::string> words;
    std::size_t start = 0;
    while (start <= key.size()) {
      const std::size_t end = key.find(' ', start);
      words.push_back(key.substr(start, end == std::string::npos ? std::string::npos : end - start));
      if (end == std::string::npos) break;
      start = end + 1;
    }
    return words;
  }

  std::string_view rest_;
  std::string_view line_;
  int line_number_;
  std::vector<std::string_view> tokens_;
};

// Rethrows with the file name in front of the description, keeping the code.
template <typename F>
auto with_path(const std::string& path, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const WeightFileError& error) {
    throw WeightFileError(error.code(), path + ": " + error.detail());
  }
}

}  // namespace pinnpid::detail
