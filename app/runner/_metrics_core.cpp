// nanobind module app.runner._metrics_core: the runner's per-step bookkeeping (RunBookkeeping, metrics.hpp), the
// compiled twin of metrics.py's. Arrays in; the figures read back as properties.
#include "app/runner/metrics.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <string>

#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include "app/model/binding.hpp"
#include "app/model/robot_model.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using orbit::runner::RunBookkeeping;

using In = orbit::model::Array1;
using orbit::model::vector_of;

NB_MODULE(_metrics_core, m) {
  m.doc() = "Compiled run bookkeeping (Python reference: app.runner.metrics.RunBookkeeping)";

  nb::class_<RunBookkeeping>(m, "RunBookkeeping")
      .def("__init__",
           [](RunBookkeeping* self, const std::string& model_text, const nb::dict& capsules) {
             const pinocchio::Model model = orbit::model::load_model(model_text);
             new (self) RunBookkeeping(model, orbit::model::capsules_from(capsules, model));
           },
           "model_text"_a, "capsules"_a, "`capsules`: app.model.capsules.capsule_arrays of the pairs to measure.")
      .def("reset", [](RunBookkeeping& b, const In& q0) { b.reset(vector_of(q0, b.nq(), "q0")); }, "q0"_a)
      .def("step",
           [](RunBookkeeping& b, const In& q, const In& q_next) {
             b.step(vector_of(q, b.nq(), "q"), vector_of(q_next, b.nq(), "q_next"));
           },
           "q"_a, "q_next"_a)
      .def("min_distance", [](RunBookkeeping& b, const In& q) { return b.min_distance(vector_of(q, b.nq(), "q")); },
           "q"_a)
      .def_prop_ro("turn", [](const RunBookkeeping& b) { return Eigen::Vector3d(b.turn()); })
      .def_prop_ro("com_drift", &RunBookkeeping::com_drift)
      .def_prop_ro("min_all_pairs", &RunBookkeeping::min_all_pairs)
      .def_prop_ro("n_pairs", &RunBookkeeping::n_pairs);
}
