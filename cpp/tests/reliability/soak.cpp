// Soak: many controller steps of the manipulator with randomly injected measurement faults.
//
//   pinnpid_soak MODEL.pinn STEPS [SEED] [FAULT_RATE]
//
// The plant is the committed PINN itself (phi(dT, x, u) from the true state), so the loop is the
// controller and one model evaluation: what is measured is the controller, not CVODE. The
// reference jumps to a random setpoint in the inner 80 % of the position box every 200 steps.
// With probability FAULT_RATE (default 0.03) a step's measurement is corrupted by one of: a NaN
// or an Inf in one coordinate, a dropout (every coordinate NaN for 1-5 steps), a spike (one
// coordinate off by 0.3 of its box width), or an out-of-domain reading (one coordinate 50 % of
// the box width outside it). The controller runs deterministically (2 Adam iterations a step),
// so the run is repeatable and its step time comparable over the run.
//
// Fails unless, over the whole run: every applied input is finite and inside the input box;
// step() allocates nothing (counted); every non-finite measurement is reported as
// kNonFiniteMeasurement and every out-of-domain one as kMeasurementOutOfDomain; the resident
// set does not grow after the first tenth (bound kRssGrowthBoundKiB); and the median thread CPU
// time of a step in the last tenth is within kTimeGrowthBound of the first tenth's. Prints the
// status counts, the RSS and the per-tenth medians.
#include "support/allocation_counter.hpp"  // first: replaces the allocation functions

#include <time.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <random>
#include <vector>

#include "pinnpid/adaptive_pid.hpp"
#include "pinnpid/mlp.hpp"
#include "pinnpid/pinn_model.hpp"
#include "support/paper_settings.hpp"

namespace {

using Net = pinnpid::Mlp<double, 7, 64, 4, 4>;
using Controller = pinnpid::AdaptivePid<Net>;
using State = Controller::State;

// Page-granular, and the first tenth touches every path the run takes: growth beyond a few
// pages would be a leak or an unbounded structure.
constexpr long kRssGrowthBoundKiB = 64;
// Medians of thread CPU time over tenths of the run (thousands of steps each). On the project's
// 2-core KVM guest they move between ~160 and ~220 us for the same fixed work with nothing else
// running (host effects: no trend, tenths in either order), so a ratio of 2 is the honest
// margin; a real growth (an unbounded structure, denormals building up in the optimiser state)
// grows without bound over 10^6 steps.
constexpr double kTimeGrowthBound = 2.0;
constexpr int kTenths = 10;

long resident_kib() {
  std::FILE* file = std::fopen("/proc/self/statm", "r");
  if (!file) return -1;
  long size = 0, resident = 0;
  const int read = std::fscanf(file, "%ld %ld", &size, &resident);
  std::fclose(file);
  return read == 2 ? resident * 4 : -1;
}

std::int64_t thread_cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

enum Fault { kNone, kNan, kInf, kDropout, kSpike, kOutOfDomain, kFaultKinds };
const char* const kFaultNames[kFaultKinds] = {"none", "nan", "inf", "dropout", "spike", "out_of_domain"};

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s MODEL.pinn STEPS [SEED] [FAULT_RATE]\n", argv[0]);
    return 2;
  }
  const long steps = std::atol(argv[2]);
  const unsigned seed = argc > 3 ? static_cast<unsigned>(std::atol(argv[3])) : 1u;
  const double fault_rate = argc > 4 ? std::atof(argv[4]) : 0.03;
  if (steps < kTenths * 100) {
    std::fprintf(stderr, "STEPS must be at least %d\n", kTenths * 100);
    return 2;
  }
  try {
    const auto model = pinnpid::load_pinn_model<Net>(argv[1]);
    auto settings = model.default_settings();
    pinnpid_test::set_manipulator_weights(settings);
    settings.deterministic = true;
    settings.max_iterations = 2;
    Controller controller(model.net, settings);
    Net::Workspace plant_workspace;
    const auto& box = model.state_box;
    const State width = box.upper - box.lower;

    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::uniform_int_distribution<int> pick_coordinate(0, 3), pick_fault(1, kFaultKinds - 1), pick_gap(0, 4);
    auto inner_state = [&](double shrink) {
      State x;
      for (int i = 0; i < 4; ++i) x(i) = box.lower(i) + width(i) * (0.5 + shrink * (unit(rng) - 0.5));
      return x;
    };
    State x = inner_state(0.5);
    State r = State::Zero();

    const long tenth = steps / kTenths;
    std::vector<std::int64_t> durations(static_cast<std::size_t>(tenth));
    std::array<double, kTenths> median_us{};
    std::array<long, kTenths> rss_kib{};
    std::array<long, pinnpid::kStepStatusCount> statuses{};
    std::array<long, kFaultKinds> injected{};
    long bad_inputs = 0, missed_non_finite = 0, missed_out_of_domain = 0, plant_resets = 0, allocations = 0;
    int dropout_left = 0;

    for (long k = 0; k < steps; ++k) {
      if (k % 200 == 0) {
        r.setZero();
        for (int i = 0; i < 2; ++i) r(i) = box.lower(i) + width(i) * (0.1 + 0.8 * unit(rng));
      }
      // The measurement, and what was done to it.
      State y = x;
      Fault fault = kNone;
      if (dropout_left > 0) {
        fault = kDropout;
        --dropout_left;
      } else if (unit(rng) < fault_rate) {
        fault = static_cast<Fault>(pick_fault(rng));
        if (fault == kDropout) dropout_left = pick_gap(rng);
      }
      const int coordinate = pick_coordinate(rng);
      switch (fault) {
        case kNan: y(coordinate) = std::nan(""); break;
        case kInf: y(coordinate) = unit(rng) < 0.5 ? HUGE_VAL : -HUGE_VAL; break;
        case kDropout: y.setConstant(std::nan("")); break;
        case kSpike: y(coordinate) += (unit(rng) < 0.5 ? -0.3 : 0.3) * width(coordinate); break;
        case kOutOfDomain:
          y(coordinate) = unit(rng) < 0.5 ? box.lower(coordinate) - 0.5 * width(coordinate)
                                           : box.upper(coordinate) + 0.5 * width(coordinate);
          break;
        default: break;
      }
      ++injected[fault];

      allocation_counter::AllocationWindow window;
      const std::int64_t start = thread_cpu_ns();
      const auto& result = controller.step(y, r);
      const std::int64_t spent = thread_cpu_ns() - start;
      window.stop();
      allocations += window.operator_new_calls() + window.malloc_calls() + window.eigen_violations();
      durations[static_cast<std::size_t>(k % tenth)] = spent;

      ++statuses[static_cast<std::size_t>(result.status)];
      const bool admissible = result.input.allFinite() &&
                              (result.input.array() >= settings.input_box.lower.array()).all() &&
                              (result.input.array() <= settings.input_box.upper.array()).all();
      if (!admissible) ++bad_inputs;
      if ((fault == kNan || fault == kInf || fault == kDropout) && !result.has(pinnpid::StepStatus::kNonFiniteMeasurement)) {
        ++missed_non_finite;
      }
      if (fault == kOutOfDomain && !result.has(pinnpid::StepStatus::kMeasurementOutOfDomain)) ++missed_out_of_domain;

      // The plant: one ZOH interval of the model from the true state.
      Net::Input z;
      z << settings.dt, x, result.input;
      Net::Output next;
      model.net.forward(z, next, plant_workspace);
      x = next;
      // Keep the plant where the model is a plant: the harness, not the controller, resets it.
      if (!x.allFinite() || ((x - box.lower).array() < -0.5 * width.array()).any() ||
          ((x - box.upper).array() > 0.5 * width.array()).any()) {
        x = inner_state(0.5);
        ++plant_resets;
      }

      if ((k + 1) % tenth == 0 && (k + 1) / tenth <= kTenths) {
        const auto index = static_cast<std::size_t>((k + 1) / tenth - 1);
        std::nth_element(durations.begin(), durations.begin() + tenth / 2, durations.end());
        median_us[index] = 1e-3 * static_cast<double>(durations[static_cast<std::size_t>(tenth / 2)]);
        rss_kib[index] = resident_kib();
      }
    }

    const long rss_growth = rss_kib[kTenths - 1] - rss_kib[0];
    const double time_growth = median_us[kTenths - 1] / median_us[0];
    std::printf("soak: %ld steps, seed %u, fault rate %.3f, %ld plant resets\n", steps, seed, fault_rate, plant_resets);
    std::printf("injected:");
    for (int f = 0; f < kFaultKinds; ++f) std::printf(" %s %ld", kFaultNames[f], injected[static_cast<std::size_t>(f)]);
    std::printf("\nstatuses:");
    for (int s = 0; s < pinnpid::kStepStatusCount; ++s) {
      if (statuses[static_cast<std::size_t>(s)]) {
        std::printf(" %s %ld", pinnpid::to_string(static_cast<pinnpid::StepStatus>(s)), statuses[static_cast<std::size_t>(s)]);
      }
    }
    std::printf("\nnon-finite or out-of-box inputs %ld, allocations in step() %ld, unreported non-finite %ld, "
                "unreported out-of-domain %ld\n", bad_inputs, allocations, missed_non_finite, missed_out_of_domain);
    std::printf("RSS per tenth [KiB]:");
    for (long v : rss_kib) std::printf(" %ld", v);
    std::printf(" (growth %ld KiB, bound %ld)\nmedian step thread CPU time per tenth [us]:", rss_growth, kRssGrowthBoundKiB);
    for (double v : median_us) std::printf(" %.1f", v);
    std::printf(" (last / first %.3f, bound %.2f)\n", time_growth, kTimeGrowthBound);

    const bool ok = bad_inputs == 0 && allocations == 0 && missed_non_finite == 0 && missed_out_of_domain == 0 &&
                    rss_kib[0] > 0 && rss_growth <= kRssGrowthBoundKiB && time_growth <= kTimeGrowthBound;
    std::printf("%s\n", ok ? "soak passed" : "soak FAILED");
    return ok ? 0 : 1;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "pinnpid_soak: %s\n", error.what());
    return 1;
  }
}
