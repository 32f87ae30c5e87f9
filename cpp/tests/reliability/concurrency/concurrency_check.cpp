// Two controllers on one shared (const) model, stepped in two threads at the same time, must give
// bit-identical results to the same controllers stepped one after the other: the controller
// keeps all mutable state in itself and the model is only read. Deterministic mode (fixed
// iteration count, the clock never read), so the results do not depend on timing.
//
// Built twice: by the main build (ctest Concurrency.TwoThreadsMatchSequential) and with clang's
// ThreadSanitizer (Concurrency.TwoThreadsUnderThreadSanitizer, concurrency_tsan.cmake), where any
// data race aborts the run.
//
//   concurrency_check MODEL.pinn [STEPS]   (the manipulator model, 7-64x4-4)
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <thread>
#include <vector>

#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"
#include "support/paper_settings.hpp"

namespace {

using Net = pinnpid::Mlp<double, 7, 64, 4, 4>;
using Controller = pinnpid::AdaptivePid<Net>;

struct Record {
  Controller::InputVector input;
  Controller::GainVector gains;
  double cost = 0.0;
  pinnpid::StepStatus status = pinnpid::StepStatus::kInvalidSettings;
};

Controller::Settings settings_of(const pinnpid::PinnModel<Net>& model) {
  auto s = model.default_settings();
  pinnpid_test::set_manipulator_weights(s);
  s.deterministic = true;
  s.max_iterations = 4;
  return s;
}

// A closed loop on the controller's own prediction (the model is the plant), `steps` steps.
void run(Controller& controller, Controller::State x, const Controller::State& r, std::vector<Record>& out) {
  for (Record& record : out) {
    const auto& result = controller.step(x, r);
    record.input = result.input;
    record.gains = result.gains;
    record.cost = result.cost;
    record.status = result.status;
    x = controller.predicted_state(1);
  }
}

bool same(const std::vector<Record>& a, const std::vector<Record>& b, const char* name) {
  for (std::size_t k = 0; k < a.size(); ++k) {
    if (a[k].input != b[k].input || a[k].gains != b[k].gains || !(a[k].cost == b[k].cost) ||
        a[k].status != b[k].status) {
      std::printf("%s: step %zu differs between the threaded and the sequential run\n", name, k);
      return false;
    }
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s MODEL.pinn [STEPS]\n", argv[0]);
    return 2;
  }
  try {
    const auto model = pinnpid::load_pinn_model<Net>(argv[1]);
    const std::size_t steps = argc > 2 ? static_cast<std::size_t>(std::atoi(argv[2])) : 60;
    const auto settings = settings_of(model);
    const Controller::State xa(-2.0, 1.5, 0.0, 0.0), ra(0.0, 0.0, 0.0, 0.0);
    const Controller::State xb(0.5, -1.0, 0.2, 0.0), rb(1.0, 0.5, 0.0, 0.0);

    std::vector<Record> seq_a(steps), seq_b(steps), par_a(steps), par_b(steps);
    {
      Controller a(model.net, settings), b(model.net, settings);
      run(a, xa, ra, seq_a);
      run(b, xb, rb, seq_b);
    }
    {
      Controller a(model.net, settings), b(model.net, settings);
      std::thread ta([&] { run(a, xa, ra, par_a); });
      std::thread tb([&] { run(b, xb, rb, par_b); });
      ta.join();
      tb.join();
    }
    const bool ok = same(seq_a, par_a, "controller A") && same(seq_b, par_b, "controller B");
    if (ok) std::printf("%zu steps of two controllers on one model: threaded == sequential, bit for bit\n", steps);
    return ok ? 0 : 1;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "concurrency_check: %s\n", error.what());
    return 1;
  }
}
