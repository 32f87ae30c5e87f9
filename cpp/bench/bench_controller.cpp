// Controller benchmarks of pinnpid-bench, on the committed manipulator model (7-64x4-4) with
// the paper's settings and horizon 20: the cost and its adjoint gradient alone, and a whole
// deterministic step() with 1, 10 and 100 Adam iterations; and the same steps on the runtime-sized
// CapacityMlp loaded from the same file ("runtime"). The summary (bench_mlp.cpp) derives one
// optimiser iteration (rollout + gradient + Adam) as (step_100 - step_1) / 99 and prints it
// against its floor, 20 forward + Jacobian evaluations of the same network in the same run, and
// the runtime-sized iteration against the fixed-size one.
#include <memory>
#include <string>

#include <benchmark/benchmark.h>

#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/capacity_mlp.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"
#include "support/paper_settings.hpp"

namespace {

template <typename Scalar>
using Net = pinnpid::Mlp<Scalar, 7, 64, 4, 4>;

template <class Model>
const pinnpid::PinnModel<Model>& manipulator_model() {
  static const auto model = pinnpid::load_pinn_model<Model>(std::string(PINNPID_SOURCE_DIR) + "/models/manipulator.pinn");
  return model;
}

template <class Model>
typename pinnpid::AdaptivePid<Model>::Settings paper_settings(int iterations) {
  auto s = manipulator_model<Model>().default_settings();
  pinnpid_test::set_manipulator_weights(s);
  s.deterministic = true;
  s.max_iterations = iterations;
  s.gain_tolerance = typename Model::Scalar(0);  // always run the full count
  return s;
}

template <typename Scalar>
void BM_CostGradient(benchmark::State& state) {
  pinnpid::AdaptivePid<Net<Scalar>> controller(manipulator_model<Net<Scalar>>().net, paper_settings<Net<Scalar>>(1));
  using State = typename pinnpid::AdaptivePid<Net<Scalar>>::State;
  const State x(Scalar(-2.0), Scalar(1.5), Scalar(0), Scalar(0));
  const State reference = State::Zero();
  Scalar gains[6] = {2, 2, Scalar(0.3), Scalar(0.3), Scalar(0.2), Scalar(0.2)};
  Scalar gradient[6];
  for (auto _ : state) {
    benchmark::DoNotOptimize(controller.cost(x, reference, gains, gradient));
    benchmark::ClobberMemory();
  }
}

template <class Model>
void BM_Step(benchmark::State& state) {
  using Scalar = typename Model::Scalar;
  const int iterations = static_cast<int>(state.range(0));
  // On the heap: the runtime-sized controller holds its capacity (hundreds of KiB).
  auto controller_ptr =
      std::make_unique<pinnpid::AdaptivePid<Model>>(manipulator_model<Model>().net, paper_settings<Model>(iterations));
  auto& controller = *controller_ptr;
  using State = typename pinnpid::AdaptivePid<Model>::State;
  const State start = Eigen::Matrix<Scalar, 4, 1>(Scalar(-2.0), Scalar(1.5), Scalar(0), Scalar(0));
  const State reference = Eigen::Matrix<Scalar, 4, 1>::Zero();
  State x = start;
  int k = 0;
  for (auto _ : state) {
    const auto& result = controller.step(x, reference);
    benchmark::DoNotOptimize(result.input.data());
    x = controller.predicted_state(1);
    if (++k == 200) {  // restart the regulation run now and then, to stay in the transient
      k = 0;
      x = start;
      controller.reset();
    }
  }
}

#define PINNPID_CONTROLLER_BENCHMARK(function, name) \
  BENCHMARK(function)->Name(name)->Repetitions(5)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond)

PINNPID_CONTROLLER_BENCHMARK(BM_CostGradient<double>, "controller/manipulator/double/cost_gradient");
PINNPID_CONTROLLER_BENCHMARK(BM_CostGradient<float>, "controller/manipulator/float/cost_gradient");
PINNPID_CONTROLLER_BENCHMARK(BM_Step<Net<double>>, "controller/manipulator/double/step_iterations:1")->Arg(1);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<Net<double>>, "controller/manipulator/double/step_iterations:10")->Arg(10);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<Net<double>>, "controller/manipulator/double/step_iterations:100")->Arg(100);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<Net<float>>, "controller/manipulator/float/step_iterations:1")->Arg(1);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<Net<float>>, "controller/manipulator/float/step_iterations:10")->Arg(10);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<Net<float>>, "controller/manipulator/float/step_iterations:100")->Arg(100);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<pinnpid::CapacityMlp<double>>, "controller/manipulator/runtime/step_iterations:1")->Arg(1);
PINNPID_CONTROLLER_BENCHMARK(BM_Step<pinnpid::CapacityMlp<double>>, "controller/manipulator/runtime/step_iterations:100")->Arg(100);

}  // namespace
