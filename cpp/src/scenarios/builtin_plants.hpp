// The built-in plants: the one list a new plant is added to (with its registration header).
#pragma once

#include <optional>
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>

#include "plant_registration.hpp"
#include "registrations/dc_motor.hpp"
#include "registrations/manipulator.hpp"
#include "registrations/msd.hpp"
#include "registrations/two_tank.hpp"

namespace pinnpid::scenarios {

using BuiltinPlants = std::tuple<PlantRegistration<TwoLinkManipulator<double>>, PlantRegistration<MassSpringDamper<double>>,
                                 PlantRegistration<DcMotor<double>>, PlantRegistration<TwoTank<double>>>;

// fn(registration) for every built-in plant, in the order of BuiltinPlants.
template <class Fn>
void for_each_plant(Fn&& fn) {
  std::apply([&fn](auto... registrations) { (fn(registrations), ...); }, BuiltinPlants{});
}

// The names of the built-in plants, comma-separated (for error messages).
inline std::string builtin_plant_names() {
  std::string names;
  for_each_plant([&names](auto registration) {
    names += (names.empty() ? "" : ", ") + std::string(decltype(registration)::Plant::name());
  });
  return names;
}

// fn(registration) for the built-in plant called `name`; its result. Throws
// std::invalid_argument naming the known plants for any other name.
template <class Fn>
decltype(auto) with_plant(const std::string& name, Fn&& fn) {
  using Result = decltype(fn(std::get<0>(BuiltinPlants{})));
  if constexpr (std::is_void_v<Result>) {
    bool found = false;
    for_each_plant([&](auto registration) {
      if (!found && name == decltype(registration)::Plant::name()) {
        found = true;
        fn(registration);
      }
    });
    if (!found) throw std::invalid_argument("unknown plant '" + name + "' (built-in: " + builtin_plant_names() + ")");
  } else {
    std::optional<Result> result;
    for_each_plant([&](auto registration) {
      if (!result && name == decltype(registration)::Plant::name()) result.emplace(fn(registration));
    });
    if (!result) throw std::invalid_argument("unknown plant '" + name + "' (built-in: " + builtin_plant_names() + ")");
    return Result(std::move(*result));
  }
}

}  // namespace pinnpid::scenarios
