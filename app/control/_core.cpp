// The compiled control core's binding (module app.control._core). Placeholder until the controller lands.
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <pinocchio/multibody/model.hpp>
#include <coal/shape/geometric_shapes.h>
extern "C" {
#include "api.h"
}

namespace nb = nanobind;

NB_MODULE(_core, m) {
  m.doc() = "Orbit Teleop compiled control core";
  m.def("build_info", []() { return std::string("daqp C ") + "0.11.0"; });
}
