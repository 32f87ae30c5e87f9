// Every scenario's closed loop keeps the adaptive controller's step() inside its budget on the
// real clock: p99 <= 1.05 B and max <= 1.5 B, at 0.5 and 1 ms (the smallest budgets of the
// budget sweep, binding on every step) and at the default budget (10 % of dT = 20 ms). Labelled "timing" and run alone.
//
// A step's time is its wall time as the controller measured it, except for a step whose thread
// was not running for more than 0.5 B of it (descheduled: single 1-4 ms stalls, several a
// second on the 2-core test machine): for such a step the bound applies to the thread CPU time
// it used, as in the controller's timing tests.
//
// A run that misses a bound is run once more, and the scenario passes if either run meets both:
// the guest cannot see when the host preempts its virtual CPU (this VM accounts no steal time:
// /proc/stat's steal column stays put while runs measure wall p99 of 2-4 B), so such a stall
// counts as thread CPU time too. An overrun of the controller itself repeats in every run and
// still fails: in a CI run (stop 48's code) four scenarios at 0.5 ms missed twice, thread CPU p99
// up to 1.104 B, because the interrupt reserve was capped at one iteration plus the final
// evaluation (~15 us on the MSD) while the machine's ticks cost 40-120 us. With the reserve of
// docs/cpp-api.md ("Time budget") every scenario's p99 stayed below 1 B in three local runs.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

#include "closed_loop.hpp"
#include "support/locked_memory.hpp"

namespace {

using namespace pinnpid::scenarios;


// One run of a scenario at `budget_us`; whether its bounded step times meet both bounds.
bool run_within_budget(const Scenario& scenario, double budget_us, bool estimator) {
  RunOptions options;
  options.controller = "adaptive";
  options.budget_us = budget_us;
  if (estimator) {
    options.estimator_state_gain = 0.02;
    options.estimator_disturbance_gain = 0.02;
    options.regularization = 1e-3;
  }
  const RunResult r = run_scenario(scenario, options);
  const double budget = budget_us > 0.0 ? budget_us : 1e5 * scenario.dt;
  std::vector<double> bounded;
  int stalled = 0;
  for (std::size_t k = 0; k + 1 < r.rows.size(); ++k) {
    const TrajectoryRow& row = r.rows[k];
    const bool not_running = row.compute_us - row.cpu_us > 0.5 * budget;
    stalled += not_running;
    bounded.push_back(not_running ? row.cpu_us : row.compute_us);
  }
  const double p99 = percentile(bounded, 0.99), max = percentile(bounded, 1.0);
  const RunMetrics& m = r.metrics;
  const std::string name = scenario.name + (estimator ? " (estimator)" : "");
  std::printf("%s, budget %.0f us, %zu steps: wall p99 %.3f B, max %.3f B; thread CPU p99 %.3f B, max %.3f B; "
              "%d steps not running > 0.5 B (bounded by CPU time): p99 %.3f B, max %.3f B\n",
              name.c_str(), budget, bounded.size(), m.compute_p99_us / budget, m.compute_max_us / budget,
              m.compute_cpu_p99_us / budget, m.compute_cpu_max_us / budget, stalled, p99 / budget, max / budget);
  return p99 <= 1.05 * budget && max <= 1.5 * budget;
}

void check_run(const Scenario& scenario, double budget_us, bool estimator) {
  if (run_within_budget(scenario, budget_us, estimator)) return;
  std::printf("  (a bound missed: run once more)\n");
  EXPECT_TRUE(run_within_budget(scenario, budget_us, estimator))
      << scenario.name << (estimator ? " (estimator)" : "") << " missed p99 <= 1.05 B or max <= 1.5 B in two runs";
}

// Every scenario; the MSD servo scenarios also with the state estimator, whose model
// evaluation per step is inside the budget too.
void check_budget(double budget_us) {
  for (const Scenario& scenario : all_scenarios()) {
    check_run(scenario, budget_us, false);
    if (scenario.name.rfind("msd-servo", 0) == 0) check_run(scenario, budget_us, true);
  }
}

TEST(ScenarioTiming, EveryScenarioKeepsAHalfMillisecondBudget) { check_budget(500.0); }
TEST(ScenarioTiming, EveryScenarioKeepsAOneMillisecondBudget) { check_budget(1000.0); }
TEST(ScenarioTiming, EveryScenarioKeepsTheDefaultBudget) { check_budget(0.0); }

}  // namespace
