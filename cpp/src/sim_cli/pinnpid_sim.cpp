// pinnpid-sim: one closed-loop experiment of the paper against the CVODE plant.
//
//   pinnpid-sim --scenario NAME --controller NAME [--model FILE] [--preset paper|offset-free]
//               [--x0 a,b,c,d] [--budget-us N]
//               [--max-iters N] [--noise FRAC] [--seed N] [--deterministic] [--scalar double|float]
//               [--gain-schedule held|per-step|one-step-ahead]
//               [--derivative error-difference|velocity-error] [--quadrature trapezoid|simpson]
//               [--horizon N] [--mu MU] [--mu-scale one|box] [--input-rate S | --relative-input-rate S/R] [--gain-centre zero|initial|fixed|tuned|last|initial-pd|fixed-pd|tuned-pd]
//               [--fallback-gains held|fixed] [--gain-smoothness W] [--learning-rate LR] [--gains a,b,..]
//               [--barrier R0,R1] [--derivative-filter TF]
//               [--setpoint-weights B,C] [--preview]
//               [--anti-windup conditional|back-calculation] [--integral-form error|gain-weighted] [--tracking-time TT] [--rate-limit R] [--deadband E]
//               [--error-penalty-width D] [--error-weight K] [--terminal-weight K] [--input-weight K]
//               [--estimator L,LD[,LW[,LF]]] [--bias-from-measurements] [--bias-jump J] [--bias-jump-needs-flag] [--bias-restart none|mean|estimate|both]
//               [--[no-]bias-clip] [--model-distrust S] [--fault KIND@START+STEPS ...]
//               [--plant-parameters NAME=VALUE,...] [--plant-change TIME:NAME=VALUE,... ...]
//               [--realtime [--cpu N] [--priority P]] [--period-us N] [--out DIR] [--json]
//
// --preset offset-free (the default) runs the formulation of issue 15 (RunOptions::preset; the
// flags given override it), --preset paper the paper's. --input-rate S sets the rate weight on
// every input, --relative-input-rate K sets S = K R (R the scenario's input weight), which
// carries over between plants (RunOptions::relative_input_rate).
//
// --plant-parameters sets parameters of the simulated plant by name (a "real" plant that differs
// from the model the PINN was trained on; nominal-mpc predicts with it); --plant-change changes
// it from TIME on, unknown to every controller (RunOptions::plant_parameters, plant_changes).
//
// --controller tuned is the fixed PID with the scenario's grid-tuned gains
// (tools/tune_fixed_pid.py); --gains sets the gains of `fixed` (and the centre of --gain-centre
// fixed). --barrier R0,R1 ramps the barrier's rho from R0 to R1 (BarrierSettings; the paper's
// 1e4 -> 1e-3 by default) where the scenario has a gain constraint. --fallback-gains fixed (the
// offset-free preset's) switches the adaptive controller to the fixed PID's gains where the
// measurement leaves the model's domain, held (the paper's) keeps the model's last gains.
//
// --preview shows the controllers the future reference over their horizon; by default they
// see only the current reference (held over the horizon), as a PID in a plant would.
//
// --estimator L,LD[,LW[,LF]] makes the adaptive controller act on the estimate of a constant-gain
// observer on its model (state gain L on every coordinate, output-disturbance gain LD on the
// controlled ones, model-bias gain LW on every coordinate, and with LF > 0 the bias's change
// detector at the fast gain LF; AdaptivePidSettings::estimator)
// instead of the raw measurement; --bias-from-measurements makes the bias learn from
// consecutive measurements (StateEstimatorSettings::model_bias_from_measurements); --bias-jump J
// sets the change detector's band, J times the RMS (model_bias_jump, default 4);
// --bias-jump-needs-flag lets it jump only where the measurement monitor flags the coordinate
// (model_bias_jump_needs_flag); --bias-restart mean|estimate|both makes a jump restart the bias
// as a running mean and/or the estimate at the measurement (model_bias_running_mean,
// estimate_restart; default none); --bias-clip / --no-bias-clip clip the bias's samples to the
// monitor's limit or not (model_bias_clipped; the offset-free preset clips without sensor noise);
// --model-distrust S makes the estimator act on the measurement while the monitor flags more than
// the share S of the steps (model_distrust_share; default 0: off).
//
// --realtime runs the loop as a real-time thread (pinnpid/realtime.hpp: SCHED_FIFO at --priority P,
// default 80; pinned to --cpu N, default the last online CPU; memory locked; stack pre-faulted)
// and paces it: each step starts on a boundary of --period-us N (default the scenario's dT,
// i.e. wall-clock real time), so the loop sleeps between steps as a deployed one does. Where
// the process may not do any of it, pinnpid-sim stops with the reason (exit 3) instead of
// running without it. --period-us alone paces without the real-time setup.
//
// --out DIR writes DIR/trajectory.csv and DIR/metrics.json; --json prints the metrics as one
// JSON object on stdout. Without either it prints a short summary.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>

#include <unistd.h>

#include "closed_loop.hpp"
#include "pinnpid/realtime.hpp"

namespace {

using namespace pinnpid::scenarios;

void usage(std::ostream& out) {
  out << "usage: pinnpid-sim --scenario NAME --controller adaptive|fixed|tuned|pinn-mpc|nominal-mpc [--model FILE]\n"
         "         [--preset offset-free|paper (default offset-free)]\n"
         "         [--x0 a,b,...] [--budget-us N] [--max-iters N] [--noise FRAC] [--seed N] [--deterministic]\n"
         "         [--scalar double|float] [--gain-schedule held|per-step|one-step-ahead] [--derivative error-difference|velocity-error]\n"
         "         [--quadrature trapezoid|simpson] [--horizon N] [--mu MU] [--mu-scale one|box] [--input-rate S]\n"
         "         [--relative-input-rate S/R]\n"
         "         [--gain-centre zero|initial|fixed|tuned|last|initial-pd|fixed-pd|tuned-pd] [--fallback-gains held|fixed] [--gain-smoothness W] [--learning-rate LR] [--carry-adam-moments] [--optimiser adam|lbfgs] [--gains a,b,..] [--barrier R0,R1] [--derivative-filter TF] [--setpoint-weights B,C]\n         [--anti-windup conditional|back-calculation] [--integral-form error|gain-weighted] [--tracking-time TT] [--rate-limit R] [--deadband E]\n         [--error-penalty-width D] [--error-weight K] [--terminal-weight K] [--input-weight K]\n         [--preview] [--estimator L,LD[,LW[,LF]]] [--bias-from-measurements] [--bias-jump J] [--bias-jump-needs-flag] [--bias-restart none|mean|estimate|both] [--[no-]bias-clip] [--model-distrust S]\n         [--fault KIND@START+STEPS ...]\n         [--plant-parameters NAME=VALUE,...] [--plant-change TIME:NAME=VALUE,... ...]\n         [--realtime [--cpu N] [--priority P]] [--period-us N]\n         [--out DIR] [--json]\nfaults: dropout, stuck, spikes, actuator-half, payload, budget-cut\nscenarios:\n";
  for (const Scenario& s : all_scenarios()) out << "  " << s.name << ": " << s.description << "\n";
}

double parse_double(const std::string& flag, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0') throw std::invalid_argument(flag + " needs a number, got '" + text + "'");
  return v;
}

Eigen::VectorXd parse_vector(const std::string& flag, const std::string& text) {
  std::vector<double> values;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) values.push_back(parse_double(flag, item));
  return Eigen::Map<Eigen::VectorXd>(values.data(), static_cast<Eigen::Index>(values.size()));
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string scenario_name, out_dir;
    bool json = false, realtime = false, realtime_options = false;
    pinnpid::RealtimeSettings realtime_settings;
    realtime_settings.cpu = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN)) - 1;
    RunOptions options;
    options.controller.clear();
    for (int i = 1; i < argc; ++i) {
      const std::string flag = argv[i];
      const auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw std::invalid_argument(flag + " needs a value");
        return argv[++i];
      };
      if (flag == "--scenario") scenario_name = value();
      else if (flag == "--controller") options.controller = value();
      else if (flag == "--model") options.model_path = value();
      else if (flag == "--x0") options.x0 = parse_vector(flag, value());
      else if (flag == "--budget-us") options.budget_us = parse_double(flag, value());
      else if (flag == "--max-iters") options.max_iterations = static_cast<int>(parse_double(flag, value()));
      else if (flag == "--noise") options.noise = parse_double(flag, value());
      else if (flag == "--seed") options.seed = static_cast<std::uint64_t>(parse_double(flag, value()));
      else if (flag == "--deterministic") options.deterministic = true;
      else if (flag == "--scalar") options.scalar = value();
      else if (flag == "--preview") options.preview = true;
      else if (flag == "--mu") options.regularization = parse_double(flag, value());
      else if (flag == "--mu-scale") options.mu_scale = value();
      else if (flag == "--input-rate") options.input_rate_weight = parse_double(flag, value());
      else if (flag == "--relative-input-rate") options.relative_input_rate = parse_double(flag, value());
      else if (flag == "--gain-centre") options.gain_centre = value();
      else if (flag == "--fallback-gains") options.fallback_gains = value();
      else if (flag == "--gain-smoothness") options.gain_smoothness = parse_double(flag, value());
      else if (flag == "--learning-rate") options.learning_rate = parse_double(flag, value());
      else if (flag == "--carry-adam-moments") options.carry_adam_moments = true;
      else if (flag == "--optimiser") options.optimiser = value();
      else if (flag == "--gains") options.gains = parse_vector(flag, value());
      else if (flag == "--preset") options.preset = value();
      else if (flag == "--derivative-filter") options.derivative_filter = parse_double(flag, value());
      else if (flag == "--setpoint-weights") {
        const Eigen::VectorXd bc = parse_vector(flag, value());
        if (bc.size() != 2) throw std::invalid_argument("--setpoint-weights needs B,C (proportional, derivative)");
        options.setpoint_weight = bc(0);
        options.derivative_setpoint_weight = bc(1);
      }
      else if (flag == "--anti-windup") options.anti_windup = value();
      else if (flag == "--integral-form") options.integral_form = value();
      else if (flag == "--tracking-time") options.tracking_time_constant = parse_double(flag, value());
      else if (flag == "--rate-limit") options.input_rate_limit = parse_double(flag, value());
      else if (flag == "--deadband") options.error_deadband = parse_double(flag, value());
      else if (flag == "--error-penalty-width") options.error_penalty_width = parse_double(flag, value());
      else if (flag == "--error-weight") options.error_weight = parse_double(flag, value());
      else if (flag == "--terminal-weight") options.terminal_weight = parse_double(flag, value());
      else if (flag == "--input-weight") options.input_weight = parse_double(flag, value());
      else if (flag == "--barrier") {
        const Eigen::VectorXd rho = parse_vector(flag, value());
        if (rho.size() != 2 || !(rho.array() > 0.0).all()) throw std::invalid_argument("--barrier needs RHO_START,RHO_END, both > 0");
        options.barrier_rho_start = rho(0);
        options.barrier_rho_end = rho(1);
      }
      else if (flag == "--fault") options.faults.push_back(parse_fault(value()));
      else if (flag == "--plant-parameters") options.plant_parameters = parse_plant_parameters(value());
      else if (flag == "--plant-change") options.plant_changes.push_back(parse_plant_change(value()));
      else if (flag == "--estimator") {
        const Eigen::VectorXd gains = parse_vector(flag, value());
        set_estimator_gains(options, std::vector<double>(gains.data(), gains.data() + gains.size()), flag);
      }
      else if (flag == "--bias-from-measurements") options.estimator_bias_from_measurements = true;
      else if (flag == "--bias-clip") options.estimator_bias_clipped = true;
      else if (flag == "--no-bias-clip") options.estimator_bias_clipped = false;
      else if (flag == "--bias-jump-needs-flag") options.estimator_bias_jump_needs_flag = true;
      else if (flag == "--bias-restart") options.estimator_bias_restart = value();
      else if (flag == "--model-distrust") options.estimator_model_distrust_share = parse_double(flag, value());
      else if (flag == "--bias-jump") {
        options.estimator_model_bias_jump = parse_double(flag, value());
        if (!(options.estimator_model_bias_jump > 0.0)) throw std::invalid_argument("--bias-jump must be positive");
      }
      else if (flag == "--gain-schedule") options.gain_schedule = value();
      else if (flag == "--derivative") options.derivative = value();
      else if (flag == "--quadrature") options.quadrature = value();
      else if (flag == "--horizon") options.horizon = static_cast<int>(parse_double(flag, value()));
      else if (flag == "--realtime") realtime = true;
      else if (flag == "--cpu") {
        realtime_settings.cpu = static_cast<int>(parse_double(flag, value()));
        realtime_options = true;
      } else if (flag == "--priority") {
        realtime_settings.priority = static_cast<int>(parse_double(flag, value()));
        realtime_options = true;
      }
      else if (flag == "--period-us") options.period_us = parse_double(flag, value());
      else if (flag == "--out") out_dir = value();
      else if (flag == "--json") json = true;
      else if (flag == "--help" || flag == "-h") {
        usage(std::cout);
        return 0;
      } else {
        throw std::invalid_argument("unknown option '" + flag + "'");
      }
    }
    if (scenario_name.empty() || options.controller.empty()) throw std::invalid_argument("--scenario and --controller are required");
    const Scenario& scenario = find_scenario(scenario_name);
    if (options.deterministic && options.max_iterations < 0 &&
        (options.controller == "adaptive")) {
      throw std::invalid_argument("--deterministic needs --max-iters (the iteration count replaces the time budget)");
    }
    if (realtime_options && !realtime) throw std::invalid_argument("--cpu and --priority need --realtime");
    if (realtime) {
      if (!(options.period_us > 0.0)) options.period_us = scenario.dt * 1e6;
      const std::string error = pinnpid::enter_realtime(realtime_settings);
      if (!error.empty()) {
        std::cerr << "pinnpid-sim: --realtime: " << error << "\n";
        return 3;
      }
    }
    const RunResult result = run_scenario(scenario, options);
    const std::string metrics = metrics_json(result);
    if (!out_dir.empty()) {
      std::filesystem::create_directories(out_dir);
      write_trajectory_csv(result, out_dir + "/trajectory.csv");
      std::ofstream(out_dir + "/metrics.json") << metrics << "\n";
    }
    if (json) {
      std::cout << metrics << std::endl;
    } else {
      std::printf("%s / %s: %zu steps in %.1f s wall\n", result.scenario.c_str(), result.controller.c_str(),
                  result.rows.size() - 1, result.wall_s);
      for (const CoordinateMetrics& c : result.metrics.coordinates) {
        std::printf("  x%d: IAE %.4g, ISE %.4g, settling [s]:", c.index, c.iae, c.ise);
        for (double s : c.settling_time) std::printf(" %.3g", s);
        std::printf("\n");
      }
      std::printf("  input total variation:");
      for (double v : result.metrics.input_total_variation) std::printf(" %.4g", v);
      std::printf("; mean |e| over the last 5 s of each segment:");
      for (const CoordinateMetrics& c : result.metrics.coordinates) {
        for (double v : c.late_error) std::printf(" %.2g", v);
      }
      std::printf("\n");
      std::printf("  compute per step [us]: median %.0f, p99 %.0f, max %.0f (thread CPU time: %.0f, %.0f, %.0f)\n",
                  result.metrics.compute_median_us, result.metrics.compute_p99_us, result.metrics.compute_max_us,
                  result.metrics.compute_cpu_median_us, result.metrics.compute_cpu_p99_us,
                  result.metrics.compute_cpu_max_us);
      if (!out_dir.empty()) std::printf("  wrote %s/trajectory.csv and %s/metrics.json\n", out_dir.c_str(), out_dir.c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "pinnpid-sim: " << e.what() << "\n";
    usage(std::cerr);
    return 2;
  }
}
