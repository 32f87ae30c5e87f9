// pinnpid-bench (with bench_controller.cpp): the 7-64x4-4 manipulator PINN (forward, forward + Jacobian in forward and
// reverse mode; fixed-size Mlp in double and float, DynamicMlp too) and, in the same run, a
// single-threaded 512 x 512 Eigen GEMM per scalar type as the machine's practical peak. After
// the usual table it prints each MLP kernel's GFLOP/s as a fraction of that peak.
//
// FLOP count: 2 per multiply-add of the matrix products, nothing else. For In-H x L-Out:
//   forward         2 (H In + (L-1) H^2 + Out H)                       = 25,984 for 7-64x4-4
//   + Jacobian      2 ((L-1) H^2 In + Out H In)       (forward mode)   = 175,616 more
//   + Jacobian      2 ((L-1) H^2 Out + In H Out)      (reverse mode)   = 101,888 more
// Scaling, bias additions, tanh (tens of flops each) and the first tangent's row scaling are
// not counted, so the rates are of useful matrix work and slightly understate the machine load.
// GEMM N^3: 2 N^3.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <random>
#include <set>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"

namespace {

constexpr int kIn = 7;
constexpr int kHidden = 64;
constexpr int kLayers = 4;
constexpr int kOut = 4;
constexpr double kForwardFlops = 2.0 * (kHidden * kIn + (kLayers - 1) * kHidden * kHidden + kOut * kHidden);
constexpr double kForwardModeJacobianFlops = 2.0 * ((kLayers - 1) * kHidden * kHidden * kIn + kOut * kHidden * kIn);
constexpr double kReverseModeJacobianFlops = 2.0 * ((kLayers - 1) * kHidden * kHidden * kOut + kIn * kHidden * kOut);
constexpr int kGemmSize = 512;

template <typename Scalar>
using ManipulatorNet = pinnpid::Mlp<Scalar, kIn, kHidden, kLayers, kOut>;

// A random 7-64x4-4 model with the manipulator's box scaling and the residual output form.
pinnpid::MlpWeights random_manipulator_weights() {
  std::mt19937_64 rng(2024);
  std::normal_distribution<double> normal(0.0, 1.0);
  pinnpid::MlpWeights w;
  w.layer_sizes = {kIn, kHidden, kHidden, kHidden, kHidden, kOut};
  for (std::size_t l = 0; l + 1 < w.layer_sizes.size(); ++l) {
    const auto rows = static_cast<std::size_t>(w.layer_sizes[l + 1]);
    const auto cols = static_cast<std::size_t>(w.layer_sizes[l]);
    std::vector<double> weight(rows * cols), bias(rows);
    for (double& v : weight) v = normal(rng) * 1.5 / std::sqrt(static_cast<double>(cols));
    for (double& v : bias) v = 0.3 * normal(rng);
    w.weights.push_back(weight);
    w.biases.push_back(bias);
  }
  w.input_offset = {0.125, 1.5, 1.5, 0.0, 0.0, 0.0, 0.0};
  w.input_scale = {8.0, 2.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 0.48, 1.0 / 0.48};
  w.output_offset = {0.0, 0.0, 0.0, 0.0};
  w.output_scale = {1.0, 1.0, 10.0, 10.0};
  w.output_form = pinnpid::OutputForm::kInitialStateResidual;
  w.plant = "manipulator";
  w.dt = 0.2;
  w.t_max = 0.25;
  // One test sample from the fixed-size double model, so that from_weights accepts the data.
  ManipulatorNet<double> reference;
  const std::vector<double> flat = pinnpid::flat_parameters(w);
  if (!reference.assign_parameters(flat.data(), w.input_offset.data(), w.input_scale.data(), w.output_offset.data(),
                                   w.output_scale.data(), w.output_form)) {
    std::abort();
  }
  pinnpid::MlpTestSample sample;
  sample.input = {0.1, 1.0, 2.0, 0.5, -0.5, 0.1, -0.2};
  ManipulatorNet<double>::Output y;
  ManipulatorNet<double>::Jacobian J;
  reference.forward_and_jacobian(Eigen::Map<const ManipulatorNet<double>::Input>(sample.input.data()), y, J);
  sample.output.assign(y.data(), y.data() + kOut);
  for (int i = 0; i < kOut; ++i) {
    for (int j = 0; j < kIn; ++j) sample.jacobian.push_back(J(i, j));
  }
  w.test_vector.push_back(sample);
  return w;
}

const pinnpid::MlpWeights& manipulator_weights() {
  static const pinnpid::MlpWeights weights = random_manipulator_weights();
  return weights;
}

template <typename Scalar>
const ManipulatorNet<Scalar>& fixed_net() {
  static const ManipulatorNet<Scalar> net = ManipulatorNet<Scalar>::from_weights(manipulator_weights());
  return net;
}

template <typename Scalar>
const pinnpid::DynamicMlp<Scalar>& dynamic_net() {
  static const pinnpid::DynamicMlp<Scalar> net = pinnpid::DynamicMlp<Scalar>::from_weights(manipulator_weights());
  return net;
}

void set_flops(benchmark::State& state, double flops_per_call) {
  state.counters["GFLOP/s"] = benchmark::Counter(flops_per_call * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

enum class Kernel { kForward, kForwardJacobian, kForwardJacobianReverse };

double kernel_flops(Kernel kernel) {
  switch (kernel) {
    case Kernel::kForward: return kForwardFlops;
    case Kernel::kForwardJacobian: return kForwardFlops + kForwardModeJacobianFlops;
    case Kernel::kForwardJacobianReverse: return kForwardFlops + kReverseModeJacobianFlops;
  }
  return 0.0;
}

template <typename Scalar, Kernel kKernel>
void BM_FixedMlp(benchmark::State& state) {
  const ManipulatorNet<Scalar>& net = fixed_net<Scalar>();
  typename ManipulatorNet<Scalar>::Workspace ws;
  typename ManipulatorNet<Scalar>::Input z;
  z << Scalar(0.1), Scalar(1.0), Scalar(2.0), Scalar(0.5), Scalar(-0.5), Scalar(0.1), Scalar(-0.2);
  typename ManipulatorNet<Scalar>::Output y;
  typename ManipulatorNet<Scalar>::Jacobian J;
  int step = 0;
  for (auto _ : state) {
    z(0) = Scalar(0.001) * static_cast<Scalar>(step++ & 255);  // a new input every call
    if constexpr (kKernel == Kernel::kForward) {
      net.forward(z, y, ws);
    } else if constexpr (kKernel == Kernel::kForwardJacobian) {
      net.forward_and_jacobian(z, y, J, ws);
    } else {
      net.forward_and_jacobian_reverse(z, y, J, ws);
    }
    benchmark::DoNotOptimize(y.data());
    benchmark::DoNotOptimize(J.data());
    benchmark::ClobberMemory();
  }
  set_flops(state, kernel_flops(kKernel));
}

template <typename Scalar, Kernel kKernel>
void BM_DynamicMlp(benchmark::State& state) {
  const pinnpid::DynamicMlp<Scalar>& net = dynamic_net<Scalar>();
  auto ws = net.make_workspace();
  typename pinnpid::DynamicMlp<Scalar>::Vector z(kIn), y(kOut);
  z << Scalar(0.1), Scalar(1.0), Scalar(2.0), Scalar(0.5), Scalar(-0.5), Scalar(0.1), Scalar(-0.2);
  typename pinnpid::DynamicMlp<Scalar>::Matrix J(kOut, kIn);
  int step = 0;
  for (auto _ : state) {
    z(0) = Scalar(0.001) * static_cast<Scalar>(step++ & 255);
    if constexpr (kKernel == Kernel::kForward) {
      net.forward(z, y, ws);
    } else if constexpr (kKernel == Kernel::kForwardJacobian) {
      net.forward_and_jacobian(z, y, J, ws);
    } else {
      net.forward_and_jacobian_reverse(z, y, J, ws);
    }
    benchmark::DoNotOptimize(y.data());
    benchmark::DoNotOptimize(J.data());
    benchmark::ClobberMemory();
  }
  set_flops(state, kernel_flops(kKernel));
}

template <typename Scalar>
void BM_EigenGemm(benchmark::State& state) {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  const Matrix a = Matrix::Random(kGemmSize, kGemmSize);
  const Matrix b = Matrix::Random(kGemmSize, kGemmSize);
  Matrix c(kGemmSize, kGemmSize);
  for (auto _ : state) {
    c.noalias() = a * b;
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  set_flops(state, 2.0 * kGemmSize * kGemmSize * kGemmSize);
}

// Five repetitions each, summarised by their median: the machine is shared, and single runs
// vary by tens of percent.
#define PINNPID_BENCHMARK(function, name) \
  BENCHMARK(function)->Name(name)->Repetitions(5)->ReportAggregatesOnly(true)

PINNPID_BENCHMARK(BM_EigenGemm<double>, "gemm512/double")->Unit(benchmark::kMillisecond);
PINNPID_BENCHMARK(BM_EigenGemm<float>, "gemm512/float")->Unit(benchmark::kMillisecond);
PINNPID_BENCHMARK((BM_FixedMlp<double, Kernel::kForward>), "mlp7-64x4-4/fixed/double/forward");
PINNPID_BENCHMARK((BM_FixedMlp<double, Kernel::kForwardJacobian>), "mlp7-64x4-4/fixed/double/forward_jacobian");
PINNPID_BENCHMARK((BM_FixedMlp<double, Kernel::kForwardJacobianReverse>),
                  "mlp7-64x4-4/fixed/double/forward_jacobian_reverse");
PINNPID_BENCHMARK((BM_FixedMlp<float, Kernel::kForward>), "mlp7-64x4-4/fixed/float/forward");
PINNPID_BENCHMARK((BM_FixedMlp<float, Kernel::kForwardJacobian>), "mlp7-64x4-4/fixed/float/forward_jacobian");
PINNPID_BENCHMARK((BM_FixedMlp<float, Kernel::kForwardJacobianReverse>),
                  "mlp7-64x4-4/fixed/float/forward_jacobian_reverse");
PINNPID_BENCHMARK((BM_DynamicMlp<double, Kernel::kForward>), "mlp7-64x4-4/dynamic/double/forward");
PINNPID_BENCHMARK((BM_DynamicMlp<double, Kernel::kForwardJacobian>), "mlp7-64x4-4/dynamic/double/forward_jacobian");
PINNPID_BENCHMARK((BM_DynamicMlp<float, Kernel::kForward>), "mlp7-64x4-4/dynamic/float/forward");
PINNPID_BENCHMARK((BM_DynamicMlp<float, Kernel::kForwardJacobian>), "mlp7-64x4-4/dynamic/float/forward_jacobian");

// Console output as usual, plus the per-run numbers for the summary.
class SummaryReporter : public benchmark::ConsoleReporter {
 public:
  struct Result {
    double nanoseconds_per_call;
    double gflops;
  };

  // Keeps single runs (no repetitions requested) and medians (repetitions), which replace them.
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& run : runs) {
      const bool median = run.run_type == Run::RT_Aggregate && run.aggregate_name == "median";
      if (run.error_occurred || !(median || run.run_type == Run::RT_Iteration)) continue;
      const std::string name = run.run_name.function_name;  // without "/repeats:5"
      if (!median && medians_.count(name) != 0) continue;
      const auto counter = run.counters.find("GFLOP/s");
      // CPU time, as Google Benchmark's rate counters use: on a shared machine it is the
      // kernel's own cost, without the time other processes held the core.
      const double seconds = run.cpu_accumulated_time / static_cast<double>(run.iterations);
      results_[name] = {seconds * 1e9, counter == run.counters.end() ? 0.0 : counter->second.value};
      if (median) medians_.insert(name);
    }
    ConsoleReporter::ReportRuns(runs);
  }

  const std::map<std::string, Result>& results() const { return results_; }

 private:
  std::map<std::string, Result> results_;
  std::set<std::string> medians_;
};

// One optimiser iteration from the step() benchmarks (bench_controller.cpp), against the floor
// of its model work: the horizon's 20 forward + Jacobian evaluations.
void print_controller_summary(const std::map<std::string, SummaryReporter::Result>& results) {
  bool header = false;
  for (const char* scalar : {"double", "float"}) {
    const std::string prefix = std::string("controller/manipulator/") + scalar + "/";
    const auto one = results.find(prefix + "step_iterations:1");
    const auto hundred = results.find(prefix + "step_iterations:100");
    const auto jacobian = results.find(std::string("mlp7-64x4-4/fixed/") + scalar + "/forward_jacobian");
    if (one == results.end() || hundred == results.end()) continue;
    if (!header) {
      std::printf("\nController, manipulator model, horizon 20 (CPU time, median):\n");
      header = true;
    }
    const double iteration_us = (hundred->second.nanoseconds_per_call - one->second.nanoseconds_per_call) / 99.0 * 1e-3;
    std::printf("  %-6s one optimiser iteration (rollout + gradient + Adam): %.1f us", scalar, iteration_us);
    if (jacobian != results.end()) {
      const double floor_us = 20.0 * jacobian->second.nanoseconds_per_call * 1e-3;
      std::printf(" = %.2f x its 20 forward + Jacobian evaluations (%.1f us)", iteration_us / floor_us, floor_us);
    }
    std::printf("\n  %-6s step() with 1 / 100 iterations: %.1f / %.1f us\n", scalar,
                one->second.nanoseconds_per_call * 1e-3, hundred->second.nanoseconds_per_call * 1e-3);
    if (std::string(scalar) == "double") {
      std::printf("  Target: one iteration in double <= 200 us: %s\n", iteration_us <= 200.0 ? "met" : "NOT met");
      const auto runtime_one = results.find("controller/manipulator/runtime/step_iterations:1");
      const auto runtime_hundred = results.find("controller/manipulator/runtime/step_iterations:100");
      if (runtime_one != results.end() && runtime_hundred != results.end()) {
        const double runtime_us =
            (runtime_hundred->second.nanoseconds_per_call - runtime_one->second.nanoseconds_per_call) / 99.0 * 1e-3;
        std::printf("  runtime-sized CapacityMlp, same file: one iteration %.1f us = %.2f x the fixed-size one "
                    "(target <= 1.3 x: %s)\n",
                    runtime_us, runtime_us / iteration_us, runtime_us <= 1.3 * iteration_us ? "met" : "NOT met");
      }
    }
  }
}

void print_summary(const std::map<std::string, SummaryReporter::Result>& results) {
  std::printf("\nMLP kernels against a single-threaded 512^3 Eigen GEMM of the same scalar type\n"
              "(2 flops per multiply-add; CPU time, median of the repetitions):\n");
  std::printf("  %-48s %12s %10s %10s\n", "kernel", "CPU ns/call", "GFLOP/s", "of peak");
  for (const char* scalar : {"double", "float"}) {
    const auto gemm = results.find(std::string("gemm512/") + scalar);
    if (gemm == results.end()) continue;
    std::printf("  %-48s %12.0f %10.2f %9.0f%%\n", gemm->first.c_str(), gemm->second.nanoseconds_per_call,
                gemm->second.gflops, 100.0);
    for (const auto& [name, result] : results) {
      if (name.rfind("mlp", 0) != 0 || name.find(std::string("/") + scalar + "/") == std::string::npos) continue;
      std::printf("  %-48s %12.1f %10.2f %9.1f%%\n", name.c_str(), result.nanoseconds_per_call, result.gflops,
                  100.0 * result.gflops / gemm->second.gflops);
    }
  }
  print_controller_summary(results);
  const auto target = results.find("mlp7-64x4-4/fixed/double/forward_jacobian");
  if (target != results.end()) {
    std::printf("\nTarget: forward + Jacobian of 7-64x4-4 in double <= 10 us: %.2f us (%s)\n",
                target->second.nanoseconds_per_call * 1e-3,
                target->second.nanoseconds_per_call <= 10e3 ? "met" : "NOT met");
  }
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  SummaryReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  print_summary(reporter.results());
  benchmark::Shutdown();
  return 0;
}
