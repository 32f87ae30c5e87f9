// A plant's parameters by name, from the one list each Params struct keeps (its for_each):
// the bindings and the report read and set them through these, never through a second list.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace pinnpid {

// Every (name, value) of `params`, in the order of its for_each.
template <class Params>
std::vector<std::pair<std::string, double>> named_values(const Params& params) {
  std::vector<std::pair<std::string, double>> values;
  Params::for_each(params, [&values](const std::string& name, const double& value) { values.emplace_back(name, value); });
  return values;
}

// Every parameter name of `params`, comma-separated (for the message that refuses an unknown one).
template <class Params>
std::string parameter_names(const Params& params) {
  std::string names;
  for (const auto& entry : named_values(params)) names += (names.empty() ? "" : ", ") + entry.first;
  return names;
}

// Sets the parameter called `name`; false if `params` has none of that name.
template <class Params>
bool set_named_value(Params& params, const std::string& name, double value) {
  bool found = false;
  Params::for_each(params, [&](const std::string& candidate, double& slot) {
    if (candidate == name) {
      slot = value;
      found = true;
    }
  });
  return found;
}

}  // namespace pinnpid
