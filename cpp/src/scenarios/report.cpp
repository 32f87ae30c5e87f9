// trajectory.csv and the metrics JSON of a closed-loop run.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "closed_loop.hpp"
#include "builtin_plants.hpp"

namespace pinnpid::scenarios {

std::string number_text(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buffer[32];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buffer, sizeof buffer, "%.*g", precision, v);
    if (std::strtod(buffer, nullptr) == v) break;
  }
  return buffer;
}

namespace {

// JSON has no NaN or Inf: null.
std::string json_number(double v) { return std::isfinite(v) ? number_text(v) : "null"; }

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

std::string json_array(const std::vector<double>& values) {
  std::string out = "[";
  for (std::size_t i = 0; i < values.size(); ++i) out += (i ? ", " : "") + json_number(values[i]);
  return out + "]";
}

}  // namespace

void write_trajectory_csv(const RunResult& result, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error("cannot write '" + path + "'");
  const TrajectoryRow& first = result.rows.front();
  out << "t";
  for (Eigen::Index i = 0; i < first.x.size(); ++i) out << ",x" << i;
  for (Eigen::Index i = 0; i < first.x.size(); ++i) out << ",ref" << i;
  for (Eigen::Index i = 0; i < first.input.size(); ++i) out << ",u" << i;
  for (std::size_t i = 0; i < result.gain_names.size(); ++i) out << ",gain" << i;
  out << ",cost,iterations,compute_us,status\n";
  for (const TrajectoryRow& row : result.rows) {
    out << number_text(row.t);
    for (Eigen::Index i = 0; i < row.x.size(); ++i) out << ',' << number_text(row.x(i));
    for (Eigen::Index i = 0; i < row.reference.size(); ++i) out << ',' << number_text(row.reference(i));
    for (Eigen::Index i = 0; i < row.input.size(); ++i) out << ',' << number_text(row.input(i));
    for (std::size_t i = 0; i < result.gain_names.size(); ++i) {
      out << ',' << (static_cast<Eigen::Index>(i) < row.gains.size() ? number_text(row.gains(static_cast<Eigen::Index>(i))) : "nan");
    }
    out << ',' << number_text(row.cost) << ',' << row.iterations << ',' << number_text(row.compute_us) << ',' << row.status << '\n';
  }
  if (!out) throw std::runtime_error("error writing '" + path + "'");
}

std::string metrics_json(const RunResult& r) {
  std::ostringstream o;
  const RunMetrics& m = r.metrics;
  o << "{\"scenario\": " << json_string(r.scenario) << ", \"controller\": " << json_string(r.controller)
    << ", \"plant\": " << json_string(r.plant) << ", \"dt\": " << json_number(r.dt) << ", \"controlled\": [";
  for (std::size_t i = 0; i < r.controlled.size(); ++i) o << (i ? ", " : "") << r.controlled[i];
  o << "], \"state_names\": [";
  for (std::size_t i = 0; i < r.state_names.size(); ++i) o << (i ? ", " : "") << json_string(r.state_names[i]);
  o << "], \"gain_names\": [";
  for (std::size_t i = 0; i < r.gain_names.size(); ++i) o << (i ? ", " : "") << json_string(r.gain_names[i]);
  o << "]";
  // The plant of the run and of the frozen-gain analysis, where it is M s^2 + D s + K.
  const std::optional<SecondOrderPlant> second_order =
      with_plant(r.plant, [](auto registration) { return decltype(registration)::second_order(); });
  if (second_order) {
    o << ", \"plant_parameters\": {\"M\": " << json_number(second_order->mass)
      << ", \"D\": " << json_number(second_order->damping) << ", \"K\": " << json_number(second_order->stiffness)
      << "}";
  }
  o << ", \"settings\": {";
  bool first = true;
  for (const auto& [key, value] : r.settings) {
    o << (first ? "" : ", ") << json_string(key) << ": " << json_string(value);
    first = false;
  }
  o << "}, \"coordinates\": [";
  for (std::size_t c = 0; c < m.coordinates.size(); ++c) {
    const CoordinateMetrics& cm = m.coordinates[c];
    o << (c ? ", " : "") << "{\"index\": " << cm.index << ", \"step_times\": " << json_array(cm.step_times)
      << ", \"settling_time_s\": " << json_array(cm.settling_time) << ", \"overshoot\": " << json_array(cm.overshoot)
      << ", \"steady_state_error\": " << json_array(cm.steady_state_error)
      << ", \"max_error_after_2s\": " << json_array(cm.max_error_after_2s)
      << ", \"max_error_after_5s\": " << json_array(cm.max_error_after_5s)
      << ", \"late_error\": " << json_array(cm.late_error) << ", \"iae\": " << json_number(cm.iae)
      << ", \"ise\": " << json_number(cm.ise) << "}";
  }
  o << "], \"input_total_variation\": " << json_array(m.input_total_variation) << ", \"status_share\": {";
  first = true;
  for (const auto& [status, share] : m.status_share) {
    o << (first ? "" : ", ") << json_string(status) << ": " << json_number(share);
    first = false;
  }
  o << "}, \"compute_us\": {\"median\": " << json_number(m.compute_median_us) << ", \"p99\": " << json_number(m.compute_p99_us)
    << ", \"max\": " << json_number(m.compute_max_us) << "}, \"compute_cpu_us\": {\"median\": "
    << json_number(m.compute_cpu_median_us) << ", \"p99\": " << json_number(m.compute_cpu_p99_us)
    << ", \"max\": " << json_number(m.compute_cpu_max_us) << "}";
  if (!m.stability_margin.empty()) {
    o << ", \"mean_crossover_rad_s\": " << json_number(m.mean_crossover_rad_s)
      << ", \"min_stability_margin\": " << json_number(m.min_stability_margin)
      << ", \"frozen_gain_analysis\": {\"t\": " << json_array(m.margin_t)
      << ", \"stability_margin\": " << json_array(m.stability_margin)
      << ", \"crossover_rad_s\": " << json_array(m.crossover_rad_s) << "}";
  }
  if (!m.faults.empty()) {
    o << ", \"faults\": [";
    for (std::size_t i = 0; i < m.faults.size(); ++i) {
      const FaultMetrics& f = m.faults[i];
      o << (i ? ", " : "") << "{\"kind\": " << json_string(f.fault.kind) << ", \"start\": " << json_number(f.fault.start)
        << ", \"steps\": " << f.fault.steps << ", \"end\": " << json_number(f.end)
        << ", \"max_error_during\": " << json_number(f.max_error_during) << ", \"band\": " << json_number(f.band)
        << ", \"recovery_s\": " << json_number(f.recovery_s) << ", \"flagged_steps\": " << f.flagged_steps
        << ", \"inputs_admissible\": " << (f.inputs_admissible ? "true" : "false") << ", \"statuses\": {";
      bool first_status = true;
      for (const auto& [status, count] : f.statuses) {
        o << (first_status ? "" : ", ") << json_string(status) << ": " << count;
        first_status = false;
      }
      o << "}}";
    }
    o << "]";
  }
  o << ", \"wall_s\": " << json_number(r.wall_s) << "}";
  return o.str();
}

}  // namespace pinnpid::scenarios
