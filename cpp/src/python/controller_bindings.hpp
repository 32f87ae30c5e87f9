// pinnpid.AdaptivePid and pinnpid.run_scenario (controller_bindings.cpp).
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

void bind_controller(pybind11::module_& mod);
