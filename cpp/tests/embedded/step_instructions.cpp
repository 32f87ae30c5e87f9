// One controller step with a fixed iteration count, for instruction counting under callgrind:
//   valgrind --tool=callgrind --collect-atstart=no --toggle-collect=pinnpid_measured_step
//       build/cpp/tests/pinnpid_step_instructions MODELS_DIR {msd|manipulator} {double|float} ITERATIONS
// Only pinnpid_measured_step (one AdaptivePid::step(), deterministic, per-step gains,
// horizon 20) is counted; model loading and construction are not.
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"

namespace {

template <class Controller>
__attribute__((noinline)) float measured(Controller& controller, const typename Controller::State& x,
                                          const typename Controller::State& r) {
  return static_cast<float>(controller.step(x, r).input(0));
}

}  // namespace

// The counted region: a plain C symbol callgrind can toggle on.
extern "C" __attribute__((noinline, noipa)) float pinnpid_measured_step(float (*run)(void*), void* context) {
  return run(context);
}

template <class Net>
int run(const std::string& path, bool manipulator, int iterations) {
  using Scalar = typename Net::Scalar;
  const auto model = pinnpid::load_pinn_model<Net>(path);
  auto s = model.default_settings();
  if (manipulator) {
    s.state_weight << Scalar(100), Scalar(100), Scalar(0.01), Scalar(0.01);
    s.input_box.lower.setConstant(Scalar(-0.48));
    s.input_box.upper.setConstant(Scalar(0.48));
    s.gain_lower.resize(6);
    s.gain_upper.resize(6);
    s.gain_lower << 0, 0, -3, -3, 0, 0;
    s.gain_upper << 3, 3, 3, 3, 3, 3;
  } else {
    s.state_weight << Scalar(1000), Scalar(1);
    s.gain_lower.setZero(3);
    s.gain_upper.setConstant(3, Scalar(5));
  }
  s.deterministic = true;
  s.max_iterations = iterations;
  s.gain_tolerance = Scalar(0);
  using Controller = pinnpid::AdaptivePid<Net>;
  auto controller = std::make_unique<Controller>(model.net, s);
  typename Controller::State x = Controller::State::Zero(), r = Controller::State::Zero();
  x(0) = Scalar(manipulator ? -2.0 : -0.7);
  if (manipulator) x(1) = Scalar(1.5);
  controller->step(x, r);  // a first step, so the counted one is a warm-started steady-state step
  struct Call {
    Controller* controller;
    typename Controller::State x, r;
  } call{controller.get(), controller->predicted_state(1), r};
  const float u = pinnpid_measured_step(
      [](void* context) {
        auto* c = static_cast<Call*>(context);
        return measured(*c->controller, c->x, c->r);
      },
      &call);
  std::printf("u0 %.6g\n", static_cast<double>(u));
  return 0;
}

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s MODELS_DIR {msd|manipulator} {double|float} ITERATIONS\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1], plant = argv[2], scalar = argv[3];
  const int iterations = std::atoi(argv[4]);
  const bool manipulator = plant == "manipulator";
  const std::string path = dir + (manipulator ? "/manipulator.pinn" : "/msd.pinn");
  if (manipulator) {
    return scalar == "float" ? run<pinnpid::Mlp<float, 7, 64, 4, 4>>(path, true, iterations)
                             : run<pinnpid::Mlp<double, 7, 64, 4, 4>>(path, true, iterations);
  }
  return scalar == "float" ? run<pinnpid::Mlp<float, 4, 32, 3, 2>>(path, false, iterations)
                           : run<pinnpid::Mlp<double, 4, 32, 3, 2>>(path, false, iterations);
}
