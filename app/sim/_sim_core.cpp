// nanobind module app.sim._sim_core: the kinematic simulation's base solve and the runner's per-step bookkeeping.
// Arrays in, results written into arrays the caller allocated once (a new matrix through the binding costs ~27 us).
#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include "app/runner/metrics.hpp"
#include "app/sim/kinematic.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using In = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Out = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using CMap = Eigen::Map<const Eigen::VectorXd>;
using Map = Eigen::Map<Eigen::VectorXd>;

CMap in(const In& a, std::size_t n, const char* name) {
  if (a.shape(0) != n) throw nb::value_error((std::string(name) + ": wrong length").c_str());
  return CMap(a.data(), static_cast<Eigen::Index>(n));
}

Map out(Out& a, std::size_t n, const char* name) {
  if (a.shape(0) != n) throw nb::value_error((std::string(name) + ": wrong length").c_str());
  return Map(a.data(), static_cast<Eigen::Index>(n));
}

orbit::runner::CapsulePairs capsule_pairs(
    nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig> joint,
    nb::ndarray<const double, nb::shape<-1, 4, 4>, nb::c_contig> jMc,
    nb::ndarray<const double, nb::ndim<1>, nb::c_contig> radius,
    nb::ndarray<const double, nb::ndim<1>, nb::c_contig> length,
    nb::ndarray<const int64_t, nb::shape<-1, 2>, nb::c_contig> pairs) {
  const std::size_t n = joint.shape(0);
  if (jMc.shape(0) != n || radius.shape(0) != n || length.shape(0) != n)
    throw nb::value_error("capsules: joint, jMc, radius and length need one entry per capsule");
  orbit::runner::CapsulePairs c;
  for (std::size_t k = 0; k < n; ++k) {
    c.joint.push_back(static_cast<pinocchio::JointIndex>(joint(k)));
    Eigen::Matrix4d H;
    for (int r = 0; r < 4; ++r)
      for (int s = 0; s < 4; ++s) H(r, s) = jMc(k, r, s);
    c.jMc.emplace_back(H);
    c.shape.push_back(std::make_shared<coal::Capsule>(radius(k), length(k)));
  }
  for (std::size_t p = 0; p < pairs.shape(0); ++p)
    c.pairs.emplace_back(static_cast<int>(pairs(p, 0)), static_cast<int>(pairs(p, 1)));
  return c;
}

}  // namespace

NB_MODULE(_sim_core, m) {
  m.doc() = "Compiled kinematic simulation step and run bookkeeping (Python references: app.sim.kinematic, "
            "app.runner.metrics)";

  nb::class_<orbit::sim::KinematicStepper>(m, "KinematicStepper")
      .def("__init__",
           [](orbit::sim::KinematicStepper* self, const std::string& model_text, int max_iterations, double tol) {
             new (self) orbit::sim::KinematicStepper(orbit::sim::model_from_string(model_text), max_iterations, tol);
           },
           "model_text"_a, "max_iterations"_a = 30, "tol"_a = 1e-14)
      .def("step",
           [](orbit::sim::KinematicStepper& s, const In& q, const In& v, double dt, Out& q_next, Out& v_real) {
             const auto& md = s.model();
             return s.step(in(q, md.nq, "q"), in(v, md.nv, "v"), dt, out(q_next, md.nq, "q_next"),
                           out(v_real, md.nv, "v_real"));
           },
           "q"_a, "v"_a, "dt"_a, "q_next"_a.noconvert(), "v_real"_a.noconvert(),
           "Writes q_next and the realised velocity; returns the fixed-point iterations taken.")
      .def("integrated_momentum",
           [](orbit::sim::KinematicStepper& s, const In& q, const In& q_next, double dt, Out& h) {
             const auto& md = s.model();
             s.integrated_momentum(in(q, md.nq, "q"), in(q_next, md.nq, "q_next"), dt, out(h, 6, "h"));
           },
           "q"_a, "q_next"_a, "dt"_a, "h"_a.noconvert())
      .def("com",
           [](orbit::sim::KinematicStepper& s, const In& q, Out& c) {
             out(c, 3, "c") = s.com(in(q, s.model().nq, "q"));
           },
           "q"_a, "c"_a.noconvert());

  nb::class_<orbit::runner::RunBookkeeping>(m, "RunBookkeeping")
      .def("__init__",
           [](orbit::runner::RunBookkeeping* self, const std::string& model_text,
              nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig> joint,
              nb::ndarray<const double, nb::shape<-1, 4, 4>, nb::c_contig> jMc,
              nb::ndarray<const double, nb::ndim<1>, nb::c_contig> radius,
              nb::ndarray<const double, nb::ndim<1>, nb::c_contig> length,
              nb::ndarray<const int64_t, nb::shape<-1, 2>, nb::c_contig> pairs) {
             new (self) orbit::runner::RunBookkeeping(orbit::sim::model_from_string(model_text),
                                                      capsule_pairs(joint, jMc, radius, length, pairs));
           },
           "model_text"_a, "joint"_a, "jMc"_a, "radius"_a, "length"_a, "pairs"_a)
      .def("reset", [](orbit::runner::RunBookkeeping& b, const In& q0) { b.reset(in(q0, b.nq(), "q0")); },
           "q0"_a)
      .def("step",
           [](orbit::runner::RunBookkeeping& b, const In& q, const In& q_next) {
             b.step(in(q, b.nq(), "q"), in(q_next, b.nq(), "q_next"));
           },
           "q"_a, "q_next"_a)
      .def("min_distance",
           [](orbit::runner::RunBookkeeping& b, const In& q) { return b.min_distance(in(q, b.nq(), "q")); },
           "q"_a)
      .def("orientation_error",
           [](orbit::runner::RunBookkeeping& b, const In& q, const Eigen::Matrix3d& R_target) {
             return orbit::runner::RunBookkeeping::orientation_error(in(q, b.nq(), "q"), R_target);
           },
           "q"_a, "R_target"_a)
      .def_prop_ro("turn", [](const orbit::runner::RunBookkeeping& b) { return Eigen::Vector3d(b.turn()); })
      .def_prop_ro("com_drift", &orbit::runner::RunBookkeeping::com_drift)
      .def_prop_ro("min_all_pairs", &orbit::runner::RunBookkeeping::min_all_pairs)
      .def_prop_ro("n_pairs", &orbit::runner::RunBookkeeping::n_pairs);
}
