// The .pinn weight file (format version 1, specified in models/FORMAT.md): a line-oriented text
// file holding one MlpWeights, numbers printed with 17 significant digits so that every double
// round-trips bit-exactly, ended by an FNV-1a 64 checksum line over all preceding bytes.
//
// Parsing checks, in this order, so that each defect gets its own error code: magic
// (kBadMagic), version (kUnsupportedVersion), presence of the final checksum line
// (kTruncated), checksum (kChecksumMismatch), then every line's syntax (kMalformed, with its
// line number), activation (kUnsupportedActivation), finiteness of the parameters
// (kNonFiniteWeight) and the consistency of the whole (validate_weights).
//
// Setup-time code: allocates and throws WeightFileError. Define PINNPID_NO_FILE_IO to drop the
// functions that touch the file system (read_weight_file, write_weight_file, load_mlp) on
// targets without one; parse/serialize of in-memory text remain.
#pragma once

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "pinnpid/detail/weight_file_text.hpp"
#include "pinnpid/mlp_weights.hpp"

#if !defined(PINNPID_NO_FILE_IO)
#include <cerrno>
#include <cstring>
#include <fstream>
#include <iterator>
#endif

namespace pinnpid {

inline constexpr std::string_view kWeightFileMagic = "PINNPID-MLP";
inline constexpr int kWeightFileVersion = 1;
inline constexpr std::string_view kWeightFileChecksumPrefix = "checksum fnv1a64 ";

// FNV-1a, 64 bit, over `bytes`.
inline std::uint64_t fnv1a64(std::string_view bytes) noexcept {
  std::uint64_t hash = 0xcbf29ce484222325ULL;
  for (const char c : bytes) {
    hash ^= static_cast<unsigned char>(c);
    hash *= 0x100000001b3ULL;
  }
  return hash;
}

// The last line of a weight file whose preceding bytes are `content`, "\n" included.
inline std::string weight_file_checksum_line(std::string_view content) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(fnv1a64(content)));
  return std::string(kWeightFileChecksumPrefix) + hex + "\n";
}

// The file's text for `weights` (validated first: invalid data is never written).
inline std::string serialize_weight_file(const MlpWeights& weights) {
  using namespace detail;
  validate_weights(weights);
  std::string out;
  out += kWeightFileMagic;
  out += "\nversion " + std::to_string(kWeightFileVersion) + "\n";
  out += "plant " + weights.plant + "\n";
  out += weights.description.empty() ? std::string("description\n") : "description " + weights.description + "\n";
  out += "trained_scalar " + weights.trained_scalar + "\n";
  out += "activation " + weights.activation + "\n";
  out += std::string("output_form ") + output_form_token(weights.output_form) + "\n";
  out += "dt ";
  append_number(out, weights.dt);
  out += "\nt_max ";
  append_number(out, weights.t_max);
  out += "\nlayer_sizes " + std::to_string(weights.layer_sizes.size());
  for (const int size : weights.layer_sizes) out += " " + std::to_string(size);
  out += '\n';
  append_vector(out, "input_offset", weights.input_offset);
  append_vector(out, "input_scale", weights.input_scale);
  append_vector(out, "output_offset", weights.output_offset);
  append_vector(out, "output_scale", weights.output_scale);
  append_vector(out, "state_lower", weights.state_lower);
  append_vector(out, "state_upper", weights.state_upper);
  append_vector(out, "input_lower", weights.input_lower);
  append_vector(out, "input_upper", weights.input_upper);
  for (std::size_t l = 0; l < weights.weights.size(); ++l) {
    const std::string layer = "layer " + std::to_string(l);
    append_matrix(out, layer + " weight", weights.weights[l], static_cast<std::size_t>(weights.layer_sizes[l + 1]),
                  static_cast<std::size_t>(weights.layer_sizes[l]));
    append_vector(out, layer + " bias", weights.biases[l]);
  }
  out += "test_samples " + std::to_string(weights.test_vector.size()) + "\n";
  const auto in = static_cast<std::size_t>(weights.input_size());
  const auto outputs = static_cast<std::size_t>(weights.output_size());
  for (std::size_t k = 0; k < weights.test_vector.size(); ++k) {
    const std::string sample = "sample " + std::to_string(k);
    append_vector(out, sample + " input", weights.test_vector[k].input);
    append_vector(out, sample + " output", weights.test_vector[k].output);
    append_matrix(out, sample + " jacobian", weights.test_vector[k].jacobian, outputs, in);
  }
  out += weight_file_checksum_line(out);
  return out;
}

// Parses the text of a weight file; throws WeightFileError naming the first defect.
inline MlpWeights parse_weight_file(std::string_view text) {
  using namespace detail;
  using Code = WeightFileErrorCode;
  if (text.empty()) throw WeightFileError(Code::kTruncated, "the file is empty");
  const std::size_t magic_end = text.find('\n');
  const std::string_view magic = text.substr(0, magic_end);
  if (magic != kWeightFileMagic) {
    if (magic_end == std::string_view::npos && kWeightFileMagic.substr(0, magic.size()) == magic) {
      throw WeightFileError(Code::kTruncated, "the file ends inside its first line " + quote(magic));
    }
    throw WeightFileError(Code::kBadMagic, "line 1: expected the magic '" + std::string(kWeightFileMagic) +
                                               "' of a pinnpid weight file, got " + quote(magic));
  }
  if (magic_end == std::string_view::npos) {
    throw WeightFileError(Code::kTruncated, "the file ends after its first line");
  }
  const std::size_t version_start = magic_end + 1;
  const std::size_t version_end = text.find('\n', version_start);
  if (version_end == std::string_view::npos) {
    throw WeightFileError(Code::kTruncated, "the file ends inside its version line (line 2)");
  }
  const std::string_view version_line = text.substr(version_start, version_end - version_start);
  {
    int version = 0;
    constexpr std::string_view kVersionKey = "version ";
    const char* digits = version_line.data() + kVersionKey.size();
    const char* digits_end = version_line.data() + version_line.size();
    const bool has_key = version_line.substr(0, kVersionKey.size()) == kVersionKey;
    const auto result = has_key ? std::from_chars(digits, digits_end, version)
                                : std::from_chars_result{digits, std::errc::invalid_argument};
    if (!has_key || result.ec != std::errc() || result.ptr != digits_end) {
      throw WeightFileError(Code::kMalformed, "line 2: expected 'version <integer>', got " + quote(version_line));
    }
    if (version != kWeightFileVersion) {
      throw WeightFileError(Code::kUnsupportedVersion, "format version " + std::to_string(version) +
                                                           " is not supported (this reader knows version " +
                                                           std::to_string(kWeightFileVersion) + ")");
    }
  }
  // The checksum line is last: a file cut short at any point has none.
  std::size_t last_line_start = 0;
  int line_count = 0;
  {
    const bool ends_with_newline = text.back() == '\n';
    const std::string_view without_final_newline = ends_with_newline ? text.substr(0, text.size() - 1) : text;
    const std::size_t previous_newline = without_final_newline.rfind('\n');
    last_line_start = previous_newline == std::string_view::npos ? 0 : previous_newline + 1;
    for (const char c : without_final_newline) line_count += c == '\n' ? 1 : 0;
    ++line_count;
    const std::string_view last_line = without_final_newline.substr(last_line_start);
    const bool is_checksum_line = last_line.substr(0, 9) == "checksum ";
    if (!ends_with_newline || !is_checksum_line || last_line_start <= version_end) {
      throw WeightFileError(Code::kTruncated, "the file does not end with its checksum line (last line " +
                                                  std::to_string(line_count) + " is " + quote(last_line) +
                                                  "): it was cut short or has trailing content");
    }
    std::uint64_t stored = 0;
    const std::string_view hex = last_line.substr(std::min(last_line.size(), kWeightFileChecksumPrefix.size()));
    const auto result = std::from_chars(hex.data(), hex.data() + hex.size(), stored, 16);
    if (last_line.substr(0, kWeightFileChecksumPrefix.size()) != kWeightFileChecksumPrefix || hex.size() != 16 ||
        result.ec != std::errc() || result.ptr != hex.data() + hex.size()) {
      throw WeightFileError(Code::kMalformed, "line " + std::to_string(line_count) +
                                                  ": expected 'checksum fnv1a64 <16 hex digits>', got " +
                                                  quote(last_line));
    }
    const std::uint64_t computed = fnv1a64(text.substr(0, last_line_start));
    if (computed != stored) {
      char numbers[96];
      std::snprintf(numbers, sizeof numbers, "the file says %016llx, its content hashes to %016llx",
                    static_cast<unsigned long long>(stored), static_cast<unsigned long long>(computed));
      throw WeightFileError(Code::kChecksumMismatch,
                            std::string(numbers) + ": the file was modified or corrupted after it was written");
    }
  }

  BodyParser parser(text.substr(version_end + 1, last_line_start - version_end - 1), 3);
  MlpWeights w;
  {
    const auto& tokens = parser.next("'plant'");
    parser.expect_key(tokens, {"plant"});
    if (tokens.size() != 2) parser.fail("'plant' needs exactly one word, got " + quote(parser.line()));
    w.plant = std::string(tokens[1]);
  }
  {
    parser.next("'description'");
    const std::string_view line = parser.line();
    if (line != "description" && line.substr(0, 12) != "description ") {
      parser.fail("expected 'description', got " + quote(line));
    }
    w.description = line.size() > 12 ? std::string(line.substr(12)) : std::string();
  }
  w.trained_scalar = std::string(parser.word_line("trained_scalar"));
  if (w.trained_scalar != "float32" && w.trained_scalar != "float64") {
    parser.fail("trained_scalar must be 'float32' or 'float64', got " + quote(w.trained_scalar));
  }
  w.activation = std::string(parser.word_line("activation"));
  if (w.activation != "tanh") {
    parser.fail("activation " + quote(w.activation) + " is not supported (only 'tanh')",
                Code::kUnsupportedActivation);
  }
  {
    const std::string_view form = parser.word_line("output_form");
    if (form == "plain") {
      w.output_form = OutputForm::kPlain;
    } else if (form == "initial_state_residual") {
      w.output_form = OutputForm::kInitialStateResidual;
    } else {
      parser.fail("output_form must be 'plain' or 'initial_state_residual', got " + quote(form));
    }
  }
  w.dt = parser.number_line("dt");
  w.t_max = parser.number_line("t_max");
  {
    const auto& tokens = parser.next("'layer_sizes'");
    parser.expect_key(tokens, {"layer_sizes"});
    if (tokens.size() < 2) parser.fail("'layer_sizes' needs a count");
    const long long count = parser.integer(tokens[1], "layer_sizes count", 3, 1024);
    if (static_cast<long long>(tokens.size()) != count + 2) {
      parser.fail("layer_sizes: expected " + std::to_string(count) + " sizes, got " + std::to_string(tokens.size() - 2));
    }
    for (long long i = 0; i < count; ++i) {
      w.layer_sizes.push_back(static_cast<int>(parser.integer(tokens[static_cast<std::size_t>(i) + 2],
                                                              "layer size " + std::to_string(i), 1,
                                                              BodyParser::kMaxCount)));
    }
  }
  const long long in = w.input_size();
  const long long out = w.output_size();
  w.input_offset = parser.vector_line("input_offset", in, true);
  w.input_scale = parser.vector_line("input_scale", in, true);
  w.output_offset = parser.vector_line("output_offset", out, true);
  w.output_scale = parser.vector_line("output_scale", out, true);
  w.state_lower = parser.vector_line("state_lower", -1, false);
  w.state_upper = parser.vector_line("state_upper", static_cast<long long>(w.state_lower.size()), false);
  w.input_lower = parser.vector_line("input_lower", -1, false);
  w.input_upper = parser.vector_line("input_upper", static_cast<long long>(w.input_lower.size()), false);
  for (std::size_t l = 0; l + 1 < w.layer_sizes.size(); ++l) {
    const std::string layer = "layer " + std::to_string(l);
    w.weights.push_back(parser.matrix(layer + " weight", w.layer_sizes[l + 1], w.layer_sizes[l], true));
    w.biases.push_back(parser.vector_line(layer + " bias", w.layer_sizes[l + 1], true));
  }
  {
    const std::string_view count_token = parser.word_line("test_samples");
    const long long count = parser.integer(count_token, "test_samples", 1, BodyParser::kMaxCount);
    for (long long k = 0; k < count; ++k) {
      const std::string sample = "sample " + std::to_string(k);
      MlpTestSample test;
      test.input = parser.vector_line(sample + " input", in, false);
      test.output = parser.vector_line(sample + " output", out, false);
      test.jacobian = parser.matrix(sample + " jacobian", out, in, false);
      w.test_vector.push_back(std::move(test));
    }
  }
  if (!parser.at_end()) {
    parser.next("the checksum line");
    parser.fail("unexpected line " + quote(parser.line()) + " after the test vector");
  }
  validate_weights(w);
  return w;
}

#if !defined(PINNPID_NO_FILE_IO)

inline MlpWeights read_weight_file(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) {
    throw WeightFileError(WeightFileErrorCode::kCannotOpen,
                          "cannot open weight file '" + path + "': " + std::strerror(errno));
  }
  std::string text((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  if (file.bad()) {
    throw WeightFileError(WeightFileErrorCode::kCannotOpen, "cannot read weight file '" + path + "'");
  }
  return detail::with_path(path, [&] { return parse_weight_file(text); });
}

// Writes to PATH.tmp and renames it over PATH, so a reader never sees a half-written file.
inline void write_weight_file(const std::string& path, const MlpWeights& weights) {
  const std::string text = serialize_weight_file(weights);
  const std::string temporary = path + ".tmp";
  {
    std::ofstream file(temporary, std::ios::binary | std::ios::trunc);
    if (!file) {
      throw WeightFileError(WeightFileErrorCode::kCannotWrite,
                            "cannot create '" + temporary + "': " + std::strerror(errno));
    }
    file.write(text.data(), static_cast<std::streamsize>(text.size()));
    file.close();
    if (!file) {
      std::remove(temporary.c_str());
      throw WeightFileError(WeightFileErrorCode::kCannotWrite, "cannot write '" + temporary + "'");
    }
  }
  if (std::rename(temporary.c_str(), path.c_str()) != 0) {
    const int error = errno;
    std::remove(temporary.c_str());
    throw WeightFileError(WeightFileErrorCode::kCannotWrite,
                          "cannot rename '" + temporary + "' to '" + path + "': " + std::strerror(error));
  }
}

// read_weight_file + Net::from_weights (size check against Net, test vector).
template <class Net>
Net load_mlp(const std::string& path) {
  const MlpWeights weights = read_weight_file(path);
  return detail::with_path(path, [&] { return Net::from_weights(weights); });
}

#endif  // !PINNPID_NO_FILE_IO

}  // namespace pinnpid
