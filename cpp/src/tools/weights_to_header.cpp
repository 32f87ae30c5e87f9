// pinnpid-weights-to-header IN.pinn OUT.hpp --name IDENT [--scalar float|double]
//
// Turns a weight file into a self-contained C++17 header for targets without a file system or
// heap (MCUs): parameters, scaling, metadata and test vector as constexpr arrays, a function
// that loads them into the fixed-size pinnpid::Mlp, and a self-test against the test vector.
// The file goes through every check of the loader first (checksum, sizes, test vector in the
// chosen scalar), so a header is only ever generated from a verified model.
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/weight_file.hpp"

namespace {

struct Options {
  std::string input_path;
  std::string output_path;
  std::string name;
  bool single_precision = false;
};

[[noreturn]] void usage_error(const std::string& message) {
  std::fprintf(stderr,
               "pinnpid-weights-to-header: %s\n"
               "usage: pinnpid-weights-to-header IN.pinn OUT.hpp --name IDENT [--scalar float|double]\n",
               message.c_str());
  std::exit(2);
}

bool is_identifier(const std::string& text) {
  if (text.empty() || !(std::isalpha(static_cast<unsigned char>(text[0])) || text[0] == '_')) return false;
  for (const char c : text) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_')) return false;
  }
  return true;
}

Options parse_options(int argc, char** argv) {
  Options options;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    const std::string argument = argv[i];
    if (argument == "--name" || argument == "--scalar") {
      if (i + 1 >= argc) usage_error(argument + " needs a value");
      const std::string value = argv[++i];
      if (argument == "--name") {
        options.name = value;
      } else if (value == "float" || value == "double") {
        options.single_precision = value == "float";
      } else {
        usage_error("--scalar must be 'float' or 'double', got '" + value + "'");
      }
    } else if (!argument.empty() && argument[0] == '-') {
      usage_error("unknown option '" + argument + "'");
    } else {
      positional.push_back(argument);
    }
  }
  if (positional.size() != 2) usage_error("need exactly an input and an output path");
  if (!is_identifier(options.name)) usage_error("--name must be a C++ identifier, got '" + options.name + "'");
  options.input_path = positional[0];
  options.output_path = positional[1];
  return options;
}

// A literal of the header's scalar type that reads back to exactly the value the model uses.
std::string literal(double value, bool single_precision) {
  char text[40];
  if (single_precision) {
    std::snprintf(text, sizeof text, "%.9g", static_cast<double>(static_cast<float>(value)));
  } else {
    std::snprintf(text, sizeof text, "%.17g", value);
  }
  std::string result = text;
  if (result.find_first_of(".e") == std::string::npos) result += ".0";
  return single_precision ? result + "f" : result;
}

std::string string_literal(const std::string& text) {
  std::string result = "\"";
  for (const char c : text) {
    const auto byte = static_cast<unsigned char>(c);
    if (c == '"' || c == '\\') {
      result += '\\';
      result += c;
    } else if (byte < 0x20 || byte >= 0x7f) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\%03o", byte);  // octal: cannot swallow following digits
      result += escape;
    } else {
      result += c;
    }
  }
  return result + "\"";
}

void append_array(std::string& out, const std::string& declaration, const std::vector<double>& values,
                  bool single_precision) {
  out += declaration + " = {";
  for (std::size_t i = 0; i < values.size(); ++i) {
    out += (i % 6 == 0) ? "\n    " : " ";
    out += literal(values[i], single_precision) + ",";
  }
  out += values.empty() ? "};\n" : "\n};\n";
}

void append_table(std::string& out, const std::string& name, const std::vector<std::vector<double>>& rows,
                  std::size_t columns) {
  out += "inline constexpr std::array<std::array<double, " + std::to_string(columns) + ">, " +
         std::to_string(rows.size()) + "> " + name + " = {{\n";
  for (const auto& row : rows) {
    out += "    {{";
    for (std::size_t j = 0; j < row.size(); ++j) out += (j ? ", " : "") + literal(row[j], false);
    out += "}},\n";
  }
  out += "}};\n";
}

std::string file_name_of(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

std::string generate(const pinnpid::MlpWeights& w, const Options& options) {
  const bool f32 = options.single_precision;
  const std::string scalar = f32 ? "float" : "double";
  const int in = w.input_size();
  const int out = w.output_size();
  const int hidden = w.layer_sizes[1];
  const int layers = w.hidden_layers();
  const std::vector<double> parameters = pinnpid::flat_parameters(w);

  std::string h;
  h += "// Generated by pinnpid-weights-to-header from " + file_name_of(options.input_path) + "; do not edit.\n";
  h += "// Model for plant '" + w.plant + "': " + std::to_string(in) + " -> " + std::to_string(hidden) + " x " +
       std::to_string(layers) + " tanh -> " + std::to_string(out) + ", evaluated in " + scalar + ".\n";
  h += "// No file system, heap or exceptions needed: keep a (static) Net, call load(net) once, and\n";
  h += "// check passes_test_vector() at start-up.\n";
  h += "#pragma once\n\n#include <array>\n\n#include \"pinnpid/mlp.hpp\"\n\n";
  h += "namespace " + options.name + " {\n\n";
  h += "using Scalar = " + scalar + ";\n";
  h += "using Net = pinnpid::Mlp<Scalar, " + std::to_string(in) + ", " + std::to_string(hidden) + ", " +
       std::to_string(layers) + ", " + std::to_string(out) + ">;\n\n";
  h += "inline constexpr char kPlant[] = " + string_literal(w.plant) + ";\n";
  h += "inline constexpr char kDescription[] = " + string_literal(w.description) + ";\n";
  h += "inline constexpr char kTrainedScalar[] = " + string_literal(w.trained_scalar) + ";\n";
  h += "inline constexpr double kDt = " + literal(w.dt, false) + ";    // control interval dT [s]\n";
  h += "inline constexpr double kTMax = " + literal(w.t_max, false) + ";  // trained time range end dT + eps [s]\n";
  h += std::string("inline constexpr pinnpid::OutputForm kOutputForm = pinnpid::OutputForm::") +
       (w.output_form == pinnpid::OutputForm::kPlain ? "kPlain" : "kInitialStateResidual") + ";\n\n";
  h += "// Boxes of the training data (z = [t, x, u]).\n";
  const std::string state_array = "inline constexpr std::array<double, " + std::to_string(w.state_lower.size()) + "> ";
  const std::string input_array = "inline constexpr std::array<double, " + std::to_string(w.input_lower.size()) + "> ";
  append_array(h, state_array + "kStateLower", w.state_lower, false);
  append_array(h, state_array + "kStateUpper", w.state_upper, false);
  append_array(h, input_array + "kInputLower", w.input_lower, false);
  append_array(h, input_array + "kInputUpper", w.input_upper, false);
  h += "\n// Scaling and parameters in the flat order of Mlp::assign_parameters (per layer: W row-major, b).\n";
  append_array(h, "inline constexpr std::array<Scalar, " + std::to_string(in) + "> kInputOffset", w.input_offset, f32);
  append_array(h, "inline constexpr std::array<Scalar, " + std::to_string(in) + "> kInputScale", w.input_scale, f32);
  append_array(h, "inline constexpr std::array<Scalar, " + std::to_string(out) + "> kOutputOffset", w.output_offset, f32);
  append_array(h, "inline constexpr std::array<Scalar, " + std::to_string(out) + "> kOutputScale", w.output_scale, f32);
  append_array(h, "inline constexpr std::array<Scalar, Net::kParameterCount> kParameters", parameters, f32);
  h += "\n// Test vector: reference evaluations in float64, Jacobians row-major (Out x In).\n";
  std::vector<std::vector<double>> inputs, outputs, jacobians;
  for (const auto& sample : w.test_vector) {
    inputs.push_back(sample.input);
    outputs.push_back(sample.output);
    jacobians.push_back(sample.jacobian);
  }
  h += "inline constexpr int kTestSamples = " + std::to_string(w.test_vector.size()) + ";\n";
  append_table(h, "kTestInputs", inputs, static_cast<std::size_t>(in));
  append_table(h, "kTestOutputs", outputs, static_cast<std::size_t>(out));
  append_table(h, "kTestJacobians", jacobians, static_cast<std::size_t>(out * in));
  h += R"(
// Loads the model into `net`; false only if the output form does not fit Net (never for a
// header generated from a valid file).
[[nodiscard]] inline bool load(Net& net) noexcept {
  return net.assign_parameters(kParameters.data(), kInputOffset.data(), kInputScale.data(), kOutputOffset.data(),
                               kOutputScale.data(), kOutputForm);
}

// Largest pinnpid::test_vector_entry_error of `net` over the test vector.
inline double test_vector_max_error(const Net& net, Net::Workspace& ws) noexcept {
  double worst = 0.0;
  for (int k = 0; k < kTestSamples; ++k) {
    const auto sample = static_cast<std::size_t>(k);
    Net::Input z;
    for (int j = 0; j < Net::kInputSize; ++j) z(j) = static_cast<Scalar>(kTestInputs[sample][static_cast<std::size_t>(j)]);
    Net::Output y;
    Net::Jacobian jacobian;
    net.forward_and_jacobian(z, y, jacobian, ws);
    for (int i = 0; i < Net::kOutputSize; ++i) {
      const double output_error =
          pinnpid::test_vector_entry_error(static_cast<double>(y(i)), kTestOutputs[sample][static_cast<std::size_t>(i)]);
      worst = output_error > worst ? output_error : worst;
      for (int j = 0; j < Net::kInputSize; ++j) {
        const double expected = kTestJacobians[sample][static_cast<std::size_t>(i * Net::kInputSize + j)];
        const double error = pinnpid::test_vector_entry_error(static_cast<double>(jacobian(i, j)), expected);
        worst = error > worst ? error : worst;
      }
    }
  }
  return worst;
}

// The start-up self-test: the loaded model reproduces the file's test vector.
inline bool passes_test_vector(const Net& net, Net::Workspace& ws) noexcept {
  return test_vector_max_error(net, ws) <= pinnpid::test_vector_tolerance<Scalar>();
}

)";
  h += "}  // namespace " + options.name + "\n";
  return h;
}

void write_atomically(const std::string& path, const std::string& text) {
  const std::string temporary = path + ".tmp";
  {
    std::ofstream file(temporary, std::ios::binary | std::ios::trunc);
    file.write(text.data(), static_cast<std::streamsize>(text.size()));
    file.close();
    if (!file) throw std::runtime_error("cannot write '" + temporary + "'");
  }
  if (std::rename(temporary.c_str(), path.c_str()) != 0) {
    std::remove(temporary.c_str());
    throw std::runtime_error("cannot rename '" + temporary + "' to '" + path + "'");
  }
}

}  // namespace

int main(int argc, char** argv) {
  const Options options = parse_options(argc, argv);
  try {
    const pinnpid::MlpWeights weights = pinnpid::read_weight_file(options.input_path);
    for (int l = 1; l < weights.hidden_layers(); ++l) {
      if (weights.layer_sizes[static_cast<std::size_t>(l) + 1] != weights.layer_sizes[1]) {
        throw pinnpid::WeightFileError(pinnpid::WeightFileErrorCode::kSizeMismatch,
                                       options.input_path +
                                           ": the fixed-size Mlp needs hidden layers of equal width, got " +
                                           pinnpid::detail::join_sizes(weights.layer_sizes));
      }
    }
    // The same evaluation code as the generated Mlp, in the scalar the header will use.
    if (options.single_precision) {
      pinnpid::DynamicMlp<float>::from_weights(weights);
    } else {
      pinnpid::DynamicMlp<double>::from_weights(weights);
    }
    write_atomically(options.output_path, generate(weights, options));
    return 0;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "pinnpid-weights-to-header: %s\n", error.what());
    return 1;
  }
}
