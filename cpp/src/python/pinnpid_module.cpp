// pinnpid._core, the compiled part of the Python package pinnpid: every built-in plant (its f,
// Jacobians and parameters, from its registration), the CVODE ground-truth simulator and the MLP
// loader, so that Python training and comparison code uses exactly the C++ physics and never
// retypes a constant.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Dense>
#include <cmath>
#include <memory>
#include <optional>
#include <tuple>
#include <type_traits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "controller_bindings.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "builtin_plants.hpp"
#include "pinnpid/plants/named_parameters.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"
#include "pinnpid/weight_file.hpp"

namespace py = pybind11;

namespace {

using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// A 1-D array is one sample, a 2-D array a batch of rows; everything else is a usage error.
struct Batch {
  RowMatrix rows;
  bool single = false;
};

Batch as_batch(const Array& a, Eigen::Index width, const char* what) {
  Batch b;
  if (a.ndim() == 1) {
    b.single = true;
    if (a.shape(0) != width) {
      throw py::value_error(std::string(what) + ": expected length " + std::to_string(width) +
                            ", got " + std::to_string(a.shape(0)));
    }
    b.rows = Eigen::Map<const RowMatrix>(a.data(), 1, width);
  } else if (a.ndim() == 2) {
    if (a.shape(1) != width) {
      throw py::value_error(std::string(what) + ": expected rows of length " +
                            std::to_string(width) + ", got " + std::to_string(a.shape(1)));
    }
    b.rows = Eigen::Map<const RowMatrix>(a.data(), a.shape(0), width);
  } else {
    throw py::value_error(std::string(what) + ": expected a 1-D or 2-D array");
  }
  return b;
}

// x and u as batches of the same length (a 1-D pair is a batch of one). Callers bind the pair's
// members to named references, not a structured binding: C++17 lambdas cannot capture those.
std::pair<Batch, Batch> state_input_batches(const Array& x, const Array& u, Eigen::Index n, Eigen::Index m) {
  Batch xb = as_batch(x, n, "x");
  Batch ub = as_batch(u, m, "u");
  if (xb.rows.rows() != ub.rows.rows()) throw py::value_error("x and u: batch sizes differ");
  return {std::move(xb), std::move(ub)};
}

py::array_t<double> to_numpy(const RowMatrix& m, bool single) {
  if (single) {
    py::array_t<double> out(m.cols());
    std::copy(m.data(), m.data() + m.cols(), out.mutable_data());
    return out;
  }
  py::array_t<double> out({m.rows(), m.cols()});
  std::copy(m.data(), m.data() + m.size(), out.mutable_data());
  return out;
}

// Stack of per-sample matrices: (rows, cols) for one sample, (batch, rows, cols) for a batch.
template <class PerSample>
py::array_t<double> stacked(Eigen::Index batch, Eigen::Index rows, Eigen::Index cols, bool single,
                            PerSample&& per_sample) {
  std::vector<py::ssize_t> shape;
  if (!single) shape.push_back(batch);
  shape.push_back(rows);
  shape.push_back(cols);
  py::array_t<double> out(shape);
  double* dst = out.mutable_data();
  RowMatrix m(rows, cols);
  for (Eigen::Index k = 0; k < batch; ++k) {
    per_sample(k, m);
    std::copy(m.data(), m.data() + m.size(), dst + k * rows * cols);
  }
  return out;
}

template <int N, class BoxT>
py::array_t<double> box_to_numpy(const BoxT& box) {
  // Shape (2, n): row 0 lower, row 1 upper, so that `lo, hi = plant.state_box` unpacks.
  py::array_t<double> out({2, N});
  auto r = out.mutable_unchecked<2>();
  for (int i = 0; i < N; ++i) {
    r(0, i) = static_cast<double>(box.lower(i));
    r(1, i) = static_cast<double>(box.upper(i));
  }
  return out;
}

// The box a model file was trained on, in the same (2, n) layout as the plants' boxes.
py::array_t<double> box_to_numpy(const std::vector<double>& lower, const std::vector<double>& upper) {
  py::array_t<double> out({std::size_t{2}, lower.size()});
  auto r = out.mutable_unchecked<2>();
  for (std::size_t i = 0; i < lower.size(); ++i) {
    r(0, i) = lower[i];
    r(1, i) = upper[i];
  }
  return out;
}

template <class ParamsT>
py::dict params_to_dict(const ParamsT& p) {
  py::dict d;
  for (const auto& [name, value] : pinnpid::named_values(p)) d[py::str(name)] = value;
  return d;
}

// The parameters of a plant class from its defaults (or a registered preset) with the keyword
// arguments set by name; an unknown name or preset is an error that lists the known ones.
template <class Registration>
typename Registration::Plant::Params params_from(const std::optional<std::string>& preset, const py::kwargs& given) {
  using Params = typename Registration::Plant::Params;
  Params params;
  if (preset) {
    std::string known;
    bool found = false;
    for (const auto& [name, values] : Registration::presets()) {
      known += (known.empty() ? "" : ", ") + name;
      if (name == *preset) {
        params = values;
        found = true;
      }
    }
    if (!found) {
      throw py::value_error(std::string(Registration::kClassName) + ": unknown preset '" + *preset + "' (" +
                            (known.empty() ? std::string("it has none") : known) + ")");
    }
  }
  for (const auto& [key, value] : given) {
    const std::string name = py::cast<std::string>(key);
    const double number = py::cast<double>(value);
    if (!std::isfinite(number)) {
      throw py::value_error(std::string(Registration::kClassName) + ": parameter '" + name + "' must be finite");
    }
    if (!pinnpid::set_named_value(params, name, number)) {
      throw py::type_error(std::string(Registration::kClassName) + ": unknown parameter '" + name + "' (" +
                           pinnpid::parameter_names(Params{}) + ")");
    }
  }
  return params;
}

template <class Plant, class = void>
struct has_energy : std::false_type {};
template <class Plant>
struct has_energy<Plant, std::void_t<decltype(std::declval<const Plant&>().energy(std::declval<typename Plant::State>()))>>
    : std::true_type {};

// Binds f, dfdx, dfdu, boxes and sizes of a plant class; the same code serves every plant.
template <class Plant, class PyClass>
void bind_plant_common(PyClass& cls) {
  static constexpr int n = Plant::kStateSize;
  static constexpr int m = Plant::kInputSize;
  using State = typename Plant::State;
  using Input = typename Plant::Input;
  cls.def_property_readonly_static("state_size", [](py::object) { return n; })
      .def_property_readonly_static("input_size", [](py::object) { return m; })
      .def_property_readonly("name", [](const Plant&) { return std::string(Plant::name()); })
      .def_property_readonly("state_box", [](const Plant&) { return box_to_numpy<n>(Plant::state_box()); })
      .def_property_readonly("input_box", [](const Plant&) { return box_to_numpy<m>(Plant::input_box()); })
      .def_property_readonly("params", [](const Plant& p) { return params_to_dict(p.params()); },
                             "Every model parameter by name (the values the C++ plant uses).")
      .def(
          "f",
          [](const Plant& p, const Array& x, const Array& u) {
            const std::pair<Batch, Batch> batches = state_input_batches(x, u, n, m);
            const Batch& xb = batches.first;
            const Batch& ub = batches.second;
            RowMatrix out(xb.rows.rows(), n);
            for (Eigen::Index k = 0; k < xb.rows.rows(); ++k) {
              const State xs = xb.rows.row(k).transpose();
              const Input us = ub.rows.row(k).transpose();
              out.row(k) = p.f(xs, us).transpose();
            }
            return to_numpy(out, xb.single);
          },
          py::arg("x"), py::arg("u"), "dx/dt = f(x, u); x, u one sample (1-D) or rows of a batch (2-D).")
      .def(
          "dfdx",
          [](const Plant& p, const Array& x, const Array& u) {
            const std::pair<Batch, Batch> batches = state_input_batches(x, u, n, m);
            const Batch& xb = batches.first;
            const Batch& ub = batches.second;
            return stacked(xb.rows.rows(), n, n, xb.single, [&](Eigen::Index k, RowMatrix& J) {
              J = p.dfdx(State(xb.rows.row(k).transpose()), Input(ub.rows.row(k).transpose()));
            });
          },
          py::arg("x"), py::arg("u"))
      .def(
          "dfdu",
          [](const Plant& p, const Array& x, const Array& u) {
            const std::pair<Batch, Batch> batches = state_input_batches(x, u, n, m);
            const Batch& xb = batches.first;
            const Batch& ub = batches.second;
            return stacked(xb.rows.rows(), n, m, xb.single, [&](Eigen::Index k, RowMatrix& J) {
              J = p.dfdu(State(xb.rows.row(k).transpose()), Input(ub.rows.row(k).transpose()));
            });
          },
          py::arg("x"), py::arg("u"));
}

pinnpid::SimulatorSettings make_settings(double rtol, double atol) {
  pinnpid::SimulatorSettings s;
  s.rtol = rtol;
  s.atol = atol;
  return s;
}

std::vector<double> as_times(const Array& times) {
  if (times.ndim() != 1) throw py::value_error("times: expected a 1-D array");
  return std::vector<double>(times.data(), times.data() + times.shape(0));
}

// Dispatches a Python plant object to the C++ simulator of its type (a built-in plant's class).
template <class Fn>
auto with_plant(const py::object& plant, Fn&& fn) {
  using First = typename std::tuple_element_t<0, pinnpid::scenarios::BuiltinPlants>::Plant;
  std::optional<decltype(fn(std::declval<const First&>()))> result;
  std::string classes;
  pinnpid::scenarios::for_each_plant([&](auto registration) {
    using Plant = typename decltype(registration)::Plant;
    classes += (classes.empty() ? "pinnpid." : " or pinnpid.") + std::string(decltype(registration)::kClassName);
    if (!result && py::isinstance<Plant>(plant)) result.emplace(fn(plant.cast<const Plant&>()));
  });
  if (!result) throw py::type_error("plant: expected " + classes);
  return std::move(*result);
}

Eigen::VectorXd as_vector(const Array& a, Eigen::Index size, const char* what) {
  if (a.ndim() != 1 || a.shape(0) != size) {
    throw py::value_error(std::string(what) + ": expected a 1-D array of length " + std::to_string(size));
  }
  return Eigen::Map<const Eigen::VectorXd>(a.data(), size);
}

// The loaded runtime MLP together with the metadata of its weight file.
struct LoadedMlp {
  pinnpid::MlpWeights weights;
  pinnpid::DynamicMlp<double> net;
};

}  // namespace

PYBIND11_MODULE(_core, mod) {  // pinnpid._core, re-exported by the package pinnpid
  mod.doc() = "pinnpid: plants, CVODE ground truth and the PINN MLP of the pinnpid C++ core";

  py::register_exception<pinnpid::SimulationError>(mod, "SimulationError", PyExc_RuntimeError);
  py::register_exception<pinnpid::WeightFileError>(mod, "WeightFileError", PyExc_ValueError);

  bind_controller(mod);  // first: BUILTIN_PLANTS below holds SecondOrderRouthHurwitz objects

  // Every built-in plant's class, from its registration.
  py::dict builtin_plants;
  pinnpid::scenarios::for_each_plant([&](auto registration) {
    using Registration = decltype(registration);
    using Plant = typename Registration::Plant;
    py::class_<Plant> cls(mod, Registration::kClassName, Registration::kSummary);
    cls.def(py::init([](const std::optional<std::string>& preset, const py::kwargs& params) {
              return Plant(params_from<Registration>(preset, params));
            }),
            py::arg("preset") = py::none(),
            "The plant with its default parameters, or a registered preset's, with the given ones set by name "
            "(see .params for the names).");
    if constexpr (has_energy<Plant>::value) {
      cls.def(
          "energy",
          [](const Plant& p, const Array& x) {
            return p.energy(typename Plant::State(as_vector(x, Plant::kStateSize, "x")));
          },
          py::arg("x"), "Mechanical energy (conserved without friction, damping and input).");
    }
    bind_plant_common<Plant>(cls);
    py::dict info;
    info["class"] = cls;
    info["state_names"] = Registration::state_names();
    info["input_names"] = Registration::input_names();
    info["controlled"] = Registration::controlled();
    info["gain_names"] = Registration::gain_names();
    info["hidden_width"] = Registration::kHiddenWidth;
    info["hidden_layers"] = Registration::kHiddenLayers;
    info["dt"] = Registration::kDt;
    // info["model"]: the committed model's path, set by pinnpid/__init__.py (the package's models/).
    std::vector<std::string> presets;
    for (const auto& entry : Registration::presets()) presets.push_back(entry.first);
    info["presets"] = presets;
    std::vector<std::string> scenario_names;
    for (const auto& scenario : Registration::scenarios()) scenario_names.push_back(scenario.name);
    info["scenarios"] = scenario_names;
    const auto validation = Registration::validation_trajectory();
    py::dict trajectory;
    trajectory["name"] = validation.name;
    trajectory["x0"] = validation.x0;
    trajectory["inputs"] = validation.inputs;
    info["validation_trajectory"] = trajectory;
    const pinnpid::scenarios::FixedPidGrid grid = Registration::fixed_pid_grid();
    py::dict grid_info;
    grid_info["kp"] = grid.kp;
    grid_info["ki"] = grid.ki;
    grid_info["kd"] = grid.kd;
    info["fixed_pid_grid"] = grid_info;
    const auto constraint = Registration::stability_constraint();
    if constexpr (std::decay_t<decltype(constraint)>::kActive) info["stability_constraint"] = py::cast(constraint);
    else info["stability_constraint"] = py::none();
    builtin_plants[py::str(Plant::name())] = info;
  });
  mod.attr("BUILTIN_PLANTS") = builtin_plants;

  mod.def(
      "simulate_zoh",
      [](const py::object& plant, const Array& x0, const Array& u, const Array& times, double rtol,
         double atol) {
        return with_plant(plant, [&](const auto& p) {
          pinnpid::ZohSimulator sim(p, make_settings(rtol, atol));
          const Eigen::VectorXd x = as_vector(x0, sim.state_size(), "x0");
          const Eigen::VectorXd uu = as_vector(u, sim.input_size(), "u");
          const std::vector<double> t = as_times(times);
          RowMatrix out;
          {
            py::gil_scoped_release release;
            out = sim.simulate(x, uu, t);
          }
          return to_numpy(out, false);
        });
      },
      py::arg("plant"), py::arg("x0"), py::arg("u"), py::arg("times"), py::arg("rtol") = 1e-10,
      py::arg("atol") = 1e-12,
      "CVODE state at each time of `times` (s from the interval start, increasing, >= 0) with u "
      "held: array (len(times), n).");

  mod.def(
      "simulate_zoh_batch",
      [](const py::object& plant, const Array& x0, const Array& u, const Array& t, double rtol,
         double atol) {
        return with_plant(plant, [&](const auto& p) {
          pinnpid::ZohSimulator sim(p, make_settings(rtol, atol));
          const Batch xb = as_batch(x0, sim.state_size(), "x0");
          const Batch ub = as_batch(u, sim.input_size(), "u");
          const std::vector<double> ts = as_times(t);
          const Eigen::Index count = xb.rows.rows();
          if (ub.rows.rows() != count || static_cast<Eigen::Index>(ts.size()) != count) {
            throw py::value_error("x0, u, t: batch sizes differ");
          }
          RowMatrix out(count, sim.state_size());
          {
            py::gil_scoped_release release;
            for (Eigen::Index k = 0; k < count; ++k) {
              out.row(k) = sim.advance(xb.rows.row(k).transpose(), ub.rows.row(k).transpose(), ts[k])
                               .transpose();
            }
          }
          return to_numpy(out, false);
        });
      },
      py::arg("plant"), py::arg("x0"), py::arg("u"), py::arg("t"), py::arg("rtol") = 1e-10,
      py::arg("atol") = 1e-12,
      "State of each sample k at its own time t[k] from x0[k] with u[k] held: array (N, n).");

  py::class_<LoadedMlp>(mod, "Mlp", "A PINN weight file loaded into the runtime-sized C++ MLP.")
      .def_static(
          "load",
          [](const std::string& path) {
            pinnpid::MlpWeights w = pinnpid::read_weight_file(path);
            auto net = pinnpid::DynamicMlp<double>::from_weights(w);
            return LoadedMlp{std::move(w), std::move(net)};
          },
          py::arg("path"), "Load and verify (checksum, shapes, embedded test vector) a .pinn file.")
      .def_property_readonly("input_size", [](const LoadedMlp& m) { return m.net.input_size(); })
      .def_property_readonly("output_size", [](const LoadedMlp& m) { return m.net.output_size(); })
      .def_property_readonly("dt", [](const LoadedMlp& m) { return m.weights.dt; })
      .def_property_readonly("t_max", [](const LoadedMlp& m) { return m.weights.t_max; })
      .def_property_readonly("plant", [](const LoadedMlp& m) { return m.weights.plant; })
      .def_property_readonly("state_box",
                             [](const LoadedMlp& m) { return box_to_numpy(m.weights.state_lower, m.weights.state_upper); })
      .def_property_readonly("input_box",
                             [](const LoadedMlp& m) { return box_to_numpy(m.weights.input_lower, m.weights.input_upper); })
      .def(
          "forward",
          [](const LoadedMlp& m, const Array& z) {
            const Batch zb = as_batch(z, m.net.input_size(), "z");
            RowMatrix out(zb.rows.rows(), m.net.output_size());
            auto ws = m.net.make_workspace();
            Eigen::VectorXd y(m.net.output_size());
            for (Eigen::Index k = 0; k < zb.rows.rows(); ++k) {
              const Eigen::VectorXd zk = zb.rows.row(k).transpose();
              m.net.forward(zk, y, ws);
              out.row(k) = y.transpose();
            }
            return to_numpy(out, zb.single);
          },
          py::arg("z"), "phi(z) for z = [t, x..., u...] (1-D) or rows of a batch (2-D).")
      .def(
          "jacobian",
          [](const LoadedMlp& m, const Array& z) {
            const Batch zb = as_batch(z, m.net.input_size(), "z");
            auto ws = m.net.make_workspace();
            Eigen::MatrixXd J(m.net.output_size(), m.net.input_size());
            return stacked(zb.rows.rows(), m.net.output_size(), m.net.input_size(), zb.single,
                           [&](Eigen::Index k, RowMatrix& out) {
                             const Eigen::VectorXd zk = zb.rows.row(k).transpose();
                             m.net.jacobian(zk, J, ws);
                             out = J;
                           });
          },
          py::arg("z"), "d phi / d z: (out, in) for one sample, (batch, out, in) for a batch.");

}
