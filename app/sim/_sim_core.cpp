// nanobind module app.sim._sim_core: the kinematic simulation's base solve (kinematic.hpp), the compiled twin of
// kinematic.py's. Arrays in, results written into arrays the caller allocated once (a new matrix through the
// binding costs ~27 us).
#include "app/sim/kinematic.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include "app/model/attitude.hpp"
#include "app/model/binding.hpp"
#include "app/model/robot_model.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using In = orbit::model::Array1;
using Out = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Map = Eigen::Map<Eigen::VectorXd>;

auto in(const In& a, std::size_t n, const char* name) { return orbit::model::vector_of(a, n, name); }

Map out(Out& a, std::size_t n, const char* name) {
  if (a.shape(0) != n) throw nb::value_error((std::string(name) + ": wrong length").c_str());
  return Map(a.data(), static_cast<Eigen::Index>(n));
}

}  // namespace

NB_MODULE(_sim_core, m) {
  m.doc() = "Compiled kinematic simulation step (Python reference: app.sim.kinematic.KinematicSimulation) and the "
            "base's angle to a target (app.model.attitude)";

  m.def("orientation_error",
        [](const In& q, const Eigen::Matrix3d& R_target) {
          if (q.shape(0) < 7) throw nb::value_error("q: Pinocchio order, the base quaternion in q[3:7]");
          return orbit::model::orientation_error(orbit::model::vector_of(q, q.shape(0), "q"), R_target);
        },
        "q"_a, "R_target"_a, "|log3(R(q)^T R_target)| (rad); q in Pinocchio order.");

  nb::class_<orbit::sim::KinematicSimulation>(m, "KinematicSimulation")
      .def("__init__",
           [](orbit::sim::KinematicSimulation* self, const std::string& model_text, int max_iterations, double tol) {
             new (self) orbit::sim::KinematicSimulation(orbit::model::load_model(model_text), max_iterations, tol);
           },
           "model_text"_a, "max_iterations"_a = 30, "tol"_a = 1e-14)
      .def("step",
           [](orbit::sim::KinematicSimulation& s, const In& q, const In& v, double dt, Out& q_next, Out& v_real) {
             const auto& md = s.model();
             return s.step(in(q, md.nq, "q"), in(v, md.nv, "v"), dt, out(q_next, md.nq, "q_next"),
                           out(v_real, md.nv, "v_real"));
           },
           "q"_a, "v"_a, "dt"_a, "q_next"_a.noconvert(), "v_real"_a.noconvert(),
           "Writes q_next and the realised velocity; returns the fixed-point iterations taken.")
      .def("integrated_momentum",
           [](orbit::sim::KinematicSimulation& s, const In& q, const In& q_next, double dt, Out& h) {
             const auto& md = s.model();
             s.integrated_momentum(in(q, md.nq, "q"), in(q_next, md.nq, "q_next"), dt, out(h, 6, "h"));
           },
           "q"_a, "q_next"_a, "dt"_a, "h"_a.noconvert())
      .def("com",
           [](orbit::sim::KinematicSimulation& s, const In& q, Out& c) {
             out(c, 3, "c") = s.com(in(q, s.model().nq, "q"));
           },
           "q"_a, "c"_a.noconvert());
}
