// The .pinn reader and writer: every rejection has its own code and a message that names the
// problem, and a write -> read round trip preserves every bit.
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "mlp_test_support.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/weight_file.hpp"

namespace pinnpid {
namespace {

using Code = WeightFileErrorCode;
using SmallNet = Mlp<double, 3, 5, 2, 2>;  // z = [t, x0 (2)] -> x

MlpWeights small_weights() { return test::random_weights({3, 5, 5, 2}, OutputForm::kInitialStateResidual, 42); }

std::string temporary_path(const std::string& name) { return testing::TempDir() + "pinnpid_" + name; }

void write_text(const std::string& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  file << text;
}

std::vector<std::string> split_lines(const std::string& text) {
  std::vector<std::string> lines;
  std::size_t start = 0;
  while (start < text.size()) {
    const std::size_t end = text.find('\n', start);
    lines.push_back(text.substr(start, end - start));
    start = end + 1;
  }
  return lines;
}

std::string join_lines(const std::vector<std::string>& lines) {
  std::string text;
  for (const auto& line : lines) text += line + "\n";
  return text;
}

// 1-based number of the first line starting with `prefix`.
int line_number(const std::string& text, const std::string& prefix) {
  const std::vector<std::string> lines = split_lines(text);
  for (std::size_t i = 0; i < lines.size(); ++i) {
    if (lines[i].compare(0, prefix.size(), prefix) == 0) return static_cast<int>(i) + 1;
  }
  ADD_FAILURE() << "no line starts with " << prefix;
  return 0;
}

// Edits line `number` (1-based) with `edit` and writes a fresh, valid checksum: what a buggy
// writer (rather than corruption) would produce.
std::string edit_and_reseal(const std::string& text, int number, const std::function<void(std::string&)>& edit) {
  std::vector<std::string> lines = split_lines(text);
  edit(lines[static_cast<std::size_t>(number) - 1]);
  lines.pop_back();  // old checksum
  const std::string content = join_lines(lines);
  return content + weight_file_checksum_line(content);
}

// Replaces the `index`-th blank-separated token of a line.
void replace_token(std::string& line, std::size_t index, const std::string& token) {
  std::size_t start = 0;
  for (std::size_t i = 0; i < index; ++i) start = line.find(' ', start) + 1;
  const std::size_t end = line.find(' ', start);
  line.replace(start, end == std::string::npos ? std::string::npos : end - start, token);
}

void expect_rejected(const std::function<void()>& action, Code code, const std::vector<std::string>& fragments) {
  try {
    action();
    ADD_FAILURE() << "accepted, expected rejection '" << to_string(code) << "'";
  } catch (const WeightFileError& error) {
    EXPECT_EQ(error.code(), code) << error.what();
    const std::string message = error.what();
    EXPECT_EQ(message.rfind(std::string(to_string(code)) + ": ", 0), 0u) << message;
    for (const std::string& fragment : fragments) {
      EXPECT_NE(message.find(fragment), std::string::npos) << "message '" << message << "' lacks '" << fragment << "'";
    }
  }
}

void expect_parse_rejected(const std::string& text, Code code, const std::vector<std::string>& fragments) {
  expect_rejected([&] { parse_weight_file(text); }, code, fragments);
}

bool same_doubles(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0);
}

void expect_bit_identical(const MlpWeights& a, const MlpWeights& b) {
  EXPECT_EQ(a.layer_sizes, b.layer_sizes);
  ASSERT_EQ(a.weights.size(), b.weights.size());
  for (std::size_t l = 0; l < a.weights.size(); ++l) {
    EXPECT_TRUE(same_doubles(a.weights[l], b.weights[l])) << "layer " << l;
    EXPECT_TRUE(same_doubles(a.biases[l], b.biases[l])) << "layer " << l;
  }
  for (const auto member : {&MlpWeights::input_offset, &MlpWeights::input_scale, &MlpWeights::output_offset,
                            &MlpWeights::output_scale, &MlpWeights::state_lower, &MlpWeights::state_upper,
                            &MlpWeights::input_lower, &MlpWeights::input_upper}) {
    EXPECT_TRUE(same_doubles(a.*member, b.*member));
  }
  EXPECT_EQ(std::memcmp(&a.dt, &b.dt, sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(&a.t_max, &b.t_max, sizeof(double)), 0);
  EXPECT_EQ(a.output_form, b.output_form);
  EXPECT_EQ(a.activation, b.activation);
  EXPECT_EQ(a.plant, b.plant);
  EXPECT_EQ(a.trained_scalar, b.trained_scalar);
  EXPECT_EQ(a.description, b.description);
  ASSERT_EQ(a.test_vector.size(), b.test_vector.size());
  for (std::size_t k = 0; k < a.test_vector.size(); ++k) {
    EXPECT_TRUE(same_doubles(a.test_vector[k].input, b.test_vector[k].input));
    EXPECT_TRUE(same_doubles(a.test_vector[k].output, b.test_vector[k].output));
    EXPECT_TRUE(same_doubles(a.test_vector[k].jacobian, b.test_vector[k].jacobian));
  }
}

TEST(WeightFileTest, RoundTripPreservesEveryBit) {
  MlpWeights w = test::random_weights({4, 32, 32, 2}, OutputForm::kPlain, 7);
  // Random bit patterns cover every exponent and mantissa; then the awkward cases by name.
  std::mt19937_64 rng(8);
  for (double& value : w.weights[1]) {
    do {
      const std::uint64_t bits = rng();
      std::memcpy(&value, &bits, sizeof value);
    } while (!std::isfinite(value));
  }
  const double specials[] = {0.0,
                             -0.0,
                             std::numeric_limits<double>::denorm_min(),
                             -std::numeric_limits<double>::denorm_min(),
                             std::numeric_limits<double>::min(),
                             std::numeric_limits<double>::max(),
                             -std::numeric_limits<double>::max(),
                             std::numeric_limits<double>::epsilon(),
                             0.1,
                             1.0 / 3.0,
                             1e16,
                             123456789012345678.0,
                             1e-5,
                             5e-324 * 3};
  for (std::size_t i = 0; i < std::size(specials); ++i) {
    w.weights[0][i] = specials[i];
    w.test_vector[0].jacobian[i % w.test_vector[0].jacobian.size()] = specials[i];
  }
  w.dt = 0.1;
  w.t_max = 0.1 + 1e-17;
  w.trained_scalar = "float32";
  w.description = "round trip: UTF-8 \xc3\xa4\xc3\xb6\xc3\xbc, tabs\tand  double spaces";
  const std::string path = temporary_path("round_trip.pinn");
  write_weight_file(path, w);
  const MlpWeights read = read_weight_file(path);
  expect_bit_identical(w, read);
  EXPECT_EQ(serialize_weight_file(read), serialize_weight_file(w));
  std::remove(path.c_str());
}

TEST(WeightFileTest, AcceptsWhatItWritesAndLoadsIntoBothNetworkKinds) {
  const MlpWeights w = small_weights();
  const std::string path = temporary_path("small.pinn");
  write_weight_file(path, w);
  const SmallNet from_file = load_mlp<SmallNet>(path);
  const SmallNet from_memory = SmallNet::from_weights(w);
  const SmallNet::Input z(0.1, 0.2, -0.3);
  EXPECT_TRUE(test::same_bits(from_file.forward(z), from_memory.forward(z)));
  const DynamicMlp<double> dynamic = load_mlp<DynamicMlp<double>>(path);
  EXPECT_TRUE(test::same_bits(dynamic.forward(z), Eigen::VectorXd(from_memory.forward(z))));
  EXPECT_EQ(read_weight_file(path).plant, "random");
  std::remove(path.c_str());
}

TEST(WeightFileTest, RejectsBadMagic) {
  std::string text = serialize_weight_file(small_weights());
  text[10] = 'X';  // PINNPID-MLX
  expect_parse_rejected(text, Code::kBadMagic, {"line 1", "magic", "'PINNPID-MLX'"});
  expect_parse_rejected("#!/bin/sh\necho not a model\n", Code::kBadMagic, {"'#!/bin/sh'"});
}

TEST(WeightFileTest, RejectsFutureVersion) {
  std::string text = serialize_weight_file(small_weights());
  text.replace(text.find("version 1"), 9, "version 2");
  expect_parse_rejected(text, Code::kUnsupportedVersion, {"version 2", "version 1"});
  text.replace(text.find("version 2"), 9, "version two");
  expect_parse_rejected(text, Code::kMalformed, {"line 2", "'version two'"});
}

TEST(WeightFileTest, RejectsFileTruncatedAnywhere) {
  const std::string text = serialize_weight_file(small_weights());
  expect_parse_rejected("", Code::kTruncated, {"empty"});
  for (std::size_t length = 1; length < text.size(); length += 1 + text.size() / 97) {
    expect_parse_rejected(text.substr(0, length), Code::kTruncated, {});
  }
  // Losing only the final line end, or the whole checksum line, is truncation too.
  expect_parse_rejected(text.substr(0, text.size() - 1), Code::kTruncated, {"checksum line"});
  expect_parse_rejected(text.substr(0, text.rfind("checksum")), Code::kTruncated, {"checksum line", "cut short"});
  // So is content appended after the checksum, since the checksum must come last.
  expect_parse_rejected(text + "layer 9 bias 1 0\n", Code::kTruncated, {"trailing content"});
}

TEST(WeightFileTest, RejectsMalformedNumberWithItsLineAndField) {
  const std::string text = serialize_weight_file(small_weights());
  const int row = line_number(text, "layer 1 weight") + 3;  // third row (index 2) of layer 1's weight
  const std::string broken = edit_and_reseal(text, row, [](std::string& line) { replace_token(line, 2, "0.12x4"); });
  expect_parse_rejected(broken, Code::kMalformed,
                        {"line " + std::to_string(row) + ":", "layer 1 weight[2][2]", "'0.12x4'", "not a number"});
}

TEST(WeightFileTest, RejectsWrongCountsWithValidChecksum) {
  const std::string text = serialize_weight_file(small_weights());
  const int scale = line_number(text, "input_scale");
  expect_parse_rejected(edit_and_reseal(text, scale, [](std::string& line) { line += " 1.5"; }), Code::kMalformed,
                        {"line " + std::to_string(scale) + ":", "input_scale", "expected 3 numbers, got 4"});
  const int header = line_number(text, "layer 0 weight");
  expect_parse_rejected(edit_and_reseal(text, header, [](std::string& line) { line = "layer 0 weight 4 3"; }),
                        Code::kMalformed, {"expected a 5 x 3 matrix", "declares 4 x 3"});
  const int dt = line_number(text, "dt ");
  expect_parse_rejected(edit_and_reseal(text, dt, [](std::string& line) { line = "dt 0.5"; }), Code::kMalformed,
                        {"dt <= t_max"});
  expect_parse_rejected(edit_and_reseal(text, dt, [](std::string& line) { line = "dt nan"; }), Code::kMalformed,
                        {"line " + std::to_string(dt) + ":", "dt", "not finite"});
}

TEST(WeightFileTest, RejectsFlippedDigitByChecksum) {
  std::string text = serialize_weight_file(small_weights());
  const std::size_t position = text.find_first_of("123456789", text.find("layer 0 bias"));
  text[position] = text[position] == '9' ? '8' : static_cast<char>(text[position] + 1);
  expect_parse_rejected(text, Code::kChecksumMismatch, {"the file says", "hashes to", "modified or corrupted"});
}

TEST(WeightFileTest, RejectsNonFiniteWeightWithValidChecksum) {
  const std::string text = serialize_weight_file(small_weights());
  const int row = line_number(text, "layer 0 weight") + 2;
  expect_parse_rejected(edit_and_reseal(text, row, [](std::string& line) { replace_token(line, 1, "nan"); }),
                        Code::kNonFiniteWeight, {"line " + std::to_string(row) + ":", "layer 0 weight[1][1]", "'nan'"});
  const int bias = line_number(text, "layer 2 bias");
  expect_parse_rejected(edit_and_reseal(text, bias, [](std::string& line) { replace_token(line, 5, "-inf"); }),
                        Code::kNonFiniteWeight, {"layer 2 bias[1]", "'-inf'"});
  const int scale = line_number(text, "output_scale");
  expect_parse_rejected(edit_and_reseal(text, scale, [](std::string& line) { replace_token(line, 2, "inf"); }),
                        Code::kNonFiniteWeight, {"output_scale[0]"});
}

TEST(WeightFileTest, RejectsUnsupportedActivation) {
  const std::string text = serialize_weight_file(small_weights());
  const int line = line_number(text, "activation");
  expect_parse_rejected(edit_and_reseal(text, line, [](std::string& l) { l = "activation relu"; }),
                        Code::kUnsupportedActivation, {"'relu'", "tanh"});
}

TEST(WeightFileTest, RejectsSizeMismatchAgainstTheNetworkType) {
  const std::string path = temporary_path("size_mismatch.pinn");
  write_weight_file(path, small_weights());
  expect_rejected([&] { load_mlp<Mlp<double, 3, 6, 2, 2>>(path); }, Code::kSizeMismatch,
                  {path, "Mlp<double, In=3, Hidden=6, Layers=2, Out=2>", "expects layer sizes 3-6-6-2", "have 3-5-5-2"});
  expect_rejected([&] { load_mlp<Mlp<float, 3, 5, 3, 2>>(path); }, Code::kSizeMismatch, {"3-5-5-5-2"});
  std::remove(path.c_str());
}

TEST(WeightFileTest, RejectsWrongExpectedOutputWithValidChecksum) {
  const std::string text = serialize_weight_file(small_weights());
  const int line = line_number(text, "sample 1 output");
  const std::string wrong = edit_and_reseal(text, line, [](std::string& l) { replace_token(l, 5, "0.25"); });
  const MlpWeights w = parse_weight_file(wrong);  // the file itself is well-formed
  expect_rejected([&] { SmallNet::from_weights(w); }, Code::kTestVectorFailed,
                  {"sample 1 output[1]", "expected 0.25", "double tolerance"});
  expect_rejected([&] { Mlp<float, 3, 5, 2, 2>::from_weights(w); }, Code::kTestVectorFailed, {"float tolerance"});
  expect_rejected([&] { DynamicMlp<double>::from_weights(w); }, Code::kTestVectorFailed, {"sample 1 output[1]"});
  // A wrong Jacobian entry is caught as well.
  const int row = line_number(text, "sample 0 jacobian") + 2;  // row 1
  const std::string wrong_jacobian = edit_and_reseal(text, row, [](std::string& l) { replace_token(l, 2, "7"); });
  expect_rejected([&] { SmallNet::from_weights(parse_weight_file(wrong_jacobian)); }, Code::kTestVectorFailed,
                  {"sample 0 jacobian[1][2]"});
}

TEST(WeightFileTest, RejectsMissingFile) {
  const std::string path = temporary_path("does_not_exist.pinn");
  expect_rejected([&] { read_weight_file(path); }, Code::kCannotOpen, {path, "No such file"});
  expect_rejected([&] { load_mlp<SmallNet>(path); }, Code::kCannotOpen, {path});
}

TEST(WeightFileTest, RejectsUnwritablePath) {
  const std::string path = temporary_path("no_such_directory/model.pinn");
  expect_rejected([&] { write_weight_file(path, small_weights()); }, Code::kCannotWrite, {path});
}

TEST(WeightFileTest, SerializerRefusesInvalidWeights) {
  MlpWeights w = small_weights();
  w.weights[1][3] = std::numeric_limits<double>::quiet_NaN();
  expect_rejected([&] { serialize_weight_file(w); }, Code::kNonFiniteWeight, {"layer 1 weight[3]"});
  w = small_weights();
  w.description = "two\nlines";
  expect_rejected([&] { serialize_weight_file(w); }, Code::kMalformed, {"description"});
  w = small_weights();
  w.biases[0].pop_back();
  expect_rejected([&] { serialize_weight_file(w); }, Code::kMalformed, {"layer 0 bias has 4 entries, expected 5"});
  w = small_weights();
  w.test_vector.clear();
  expect_rejected([&] { serialize_weight_file(w); }, Code::kMalformed, {"test vector"});
}

TEST(WeightFileTest, ReadErrorsNameTheFile) {
  const std::string path = temporary_path("corrupt.pinn");
  std::string text = serialize_weight_file(small_weights());
  text[text.size() / 2] ^= 1;
  write_text(path, text);
  expect_rejected([&] { read_weight_file(path); }, Code::kChecksumMismatch, {path + ": "});
  std::remove(path.c_str());
}

// The spec's complete example must stay a valid file that a loader accepts.
TEST(WeightFileTest, FormatSpecificationExampleIsAValidFile) {
  std::ifstream spec(std::string(PINNPID_SOURCE_DIR) + "/models/FORMAT.md");
  const std::string markdown((std::istreambuf_iterator<char>(spec)), std::istreambuf_iterator<char>());
  const std::size_t heading = markdown.find("## Example: a complete file");
  ASSERT_NE(heading, std::string::npos);
  const std::size_t start = markdown.find("```\n", heading) + 4;
  const std::size_t end = markdown.find("```", start);
  const MlpWeights w = parse_weight_file(markdown.substr(start, end - start));
  EXPECT_EQ(w.layer_sizes, (std::vector<int>{2, 3, 1}));
  EXPECT_EQ(w.plant, "toy");
  const auto net = Mlp<double, 2, 3, 1, 1>::from_weights(w);
  EXPECT_NEAR(net.forward(Eigen::Vector2d(0.0, 0.0))(0), std::tanh(0.1), 1e-16);
}

}  // namespace
}  // namespace pinnpid
