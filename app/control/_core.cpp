// The compiled control core's binding (module app.control._core): the controller of controller.py in C++, one
// call per step. Arrays cross the binding without copies: the step reads q, s, Z in place and writes v and the
// step's figures into buffers allocated once, which Python reads as numpy views (`v`, `out`).
#include "app/control/controller.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <algorithm>
#include <map>
#include <sstream>
#include <string>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>
#include <pinocchio/serialization/model.hpp>

namespace nb = nanobind;
using namespace orbit;

namespace {

using Array1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Array2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Array3 = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using IntArray = nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>;
using View1 = nb::ndarray<nb::numpy, double, nb::ndim<1>>;
using View2 = nb::ndarray<nb::numpy, double, nb::ndim<2>>;

// The step's figures in `out`, read by index from Python (app/control/compiled.py names them).
enum Out : int {
  STATUS, TASK_ERROR, MOMENTUM_RESIDUAL, MIN_DISTANCE, FEATURES_VISIBLE, LEVEL2_FAILED, FAILED, T_KINEMATICS,
  T_COLLISION, T_TASKS, T_QP, N_RELAXED, RELAXED_0, RELAXED_1, MIN_PAIR, OUT_SIZE
};

Vector vec(const Array1& a, size_t n, const char* name) {
  if (a.shape(0) != n) {
    std::ostringstream msg;
    msg << name << ": expected " << n << " numbers, got " << a.shape(0);
    throw nb::value_error(msg.str().c_str());
  }
  return Eigen::Map<const Vector>(a.data(), static_cast<Eigen::Index>(n));
}

double setting(const std::map<std::string, double>& s, const char* key) {
  auto it = s.find(key);
  if (it == s.end()) throw nb::key_error(key);
  return it->second;
}

struct Core {
  Core(const std::string& model_text, int camera_frame, Array1 q_lower, Array1 q_upper, Array1 v_max, Array1 a_max,
       double base_v_max, Array1 q_d, IntArray parent_joint, IntArray parent_frame, Array3 placement, Array1 radius,
       Array1 length, IntArray pairs, const std::map<std::string, double>& s, int mode)
      : controller(make(model_text, camera_frame, q_lower, q_upper, v_max, a_max, base_v_max, q_d, parent_joint,
                        parent_frame, placement, radius, length, pairs, s, mode)),
        out(Vector::Zero(OUT_SIZE)) {}

  static Controller make(const std::string& model_text, int camera_frame, Array1 q_lower, Array1 q_upper,
                         Array1 v_max, Array1 a_max, double base_v_max, Array1 q_d, IntArray parent_joint,
                         IntArray parent_frame, Array3 placement, Array1 radius, Array1 length, IntArray pairs,
                         const std::map<std::string, double>& s, int mode) {
    pinocchio::Model model;
    model.loadFromString(model_text);
    const size_t n = static_cast<size_t>(model.nv - 6);
    JointLimits lim{vec(q_lower, n, "q_lower"), vec(q_upper, n, "q_upper"), vec(v_max, n, "v_max"),
                    vec(a_max, n, "a_max"), base_v_max};
    CapsuleArrays caps;
    const size_t K = radius.shape(0);
    if (parent_joint.size() != K || parent_frame.size() != K || length.shape(0) != K || placement.shape(0) != K ||
        placement.shape(1) != 4 || placement.shape(2) != 4)
      throw nb::value_error("capsules: one parent joint, parent frame, 4x4 placement, radius and length each");
    for (size_t i = 0; i < K; ++i) {
      caps.parent_joint.push_back(static_cast<int>(parent_joint.data()[i]));
      caps.parent_frame.push_back(static_cast<int>(parent_frame.data()[i]));
      const Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> H(placement.data() + 16 * i);
      caps.placement.emplace_back(Eigen::Matrix3d(H.topLeftCorner<3, 3>()), Eigen::Vector3d(H.topRightCorner<3, 1>()));
      caps.radius.push_back(radius.data()[i]);
      caps.length.push_back(length.data()[i]);
    }
    if (pairs.size() % 2) throw nb::value_error("pairs: rows of two capsule indices");
    for (size_t p = 0; p < pairs.size() / 2; ++p) {
      const auto i = pairs.data()[2 * p], j = pairs.data()[2 * p + 1];
      if (i < 0 || j < 0 || static_cast<size_t>(i) >= K || static_cast<size_t>(j) >= K)
        throw nb::value_error("pairs: capsule index out of range");
      caps.pairs.emplace_back(static_cast<int>(i), static_cast<int>(j));
    }
    ControllerSettings cs;
    cs.dt = setting(s, "dt");
    cs.lambda = setting(s, "lambda_");
    cs.k_posture = setting(s, "k_posture");
    cs.k_orientation = setting(s, "k_orientation");
    cs.eps = setting(s, "eps");
    cs.mu = setting(s, "mu");
    cs.mu_posture = setting(s, "mu_posture");
    cs.eps_primary = setting(s, "eps_primary");
    cs.d_s = setting(s, "d_s");
    cs.d_activation = setting(s, "d_activation");
    cs.xi = setting(s, "xi");
    cs.brake_fraction = setting(s, "brake_fraction");
    if (q_d.shape(0) != static_cast<size_t>(model.nq)) throw nb::value_error("q_d: expected nq numbers");
    const Vector qd = Eigen::Map<const Vector>(q_d.data(), model.nq);
    return Controller(model, static_cast<pinocchio::FrameIndex>(camera_frame), lim, qd, caps, cs, mode);
  }

  // Raises ValueError on a q that is not nq finite numbers (Python names it `q`).
  void step(Array1 q, nb::object s_obj, nb::object Z_obj, nb::object visible_obj, bool hold) {
    const auto nq = static_cast<size_t>(controller.model.nq);
    if (q.shape(0) != nq) throw nb::value_error("q: wrong size");
    const Eigen::Map<const Vector> qv(q.data(), controller.model.nq);
    if (!qv.allFinite()) throw nb::value_error("q: not finite");
    const RowMatrix* sp = nullptr;
    const Vector* Zp = nullptr;
    bool all_visible = false;
    if (!s_obj.is_none()) {
      const auto s = nb::cast<Array2>(s_obj);
      const auto Z = nb::cast<Array1>(Z_obj);
      const auto visible = nb::cast<nb::ndarray<const bool, nb::ndim<1>, nb::c_contig, nb::device::cpu>>(visible_obj);
      if (s.shape(1) != 2 || Z.shape(0) != s.shape(0) || visible.shape(0) != s.shape(0))
        throw nb::value_error("features: s is N x 2, Z and visible have N entries");
      all_visible = std::all_of(visible.data(), visible.data() + visible.shape(0), [](bool b) { return b; });
      s_.resize(static_cast<Eigen::Index>(s.shape(0)), 2);
      std::copy(s.data(), s.data() + 2 * s.shape(0), s_.data());
      Z_ = Eigen::Map<const Vector>(Z.data(), static_cast<Eigen::Index>(Z.shape(0)));
      if (controller.visual.has_s_d && controller.visual.s_d.rows() != s_.rows())
        throw nb::value_error("features: not as many points as the target");
      sp = &s_;
      Zp = &Z_;
    }
    controller.step(qv, sp, Zp, all_visible, hold);
    const auto& o = controller.out;
    out[STATUS] = o.status;
    out[TASK_ERROR] = o.task_error;
    out[MOMENTUM_RESIDUAL] = o.momentum_residual;
    out[MIN_DISTANCE] = o.min_distance;
    out[FEATURES_VISIBLE] = o.features_visible;
    out[LEVEL2_FAILED] = o.level2_failed;
    out[FAILED] = o.failed;
    out[T_KINEMATICS] = o.t_kinematics;
    out[T_COLLISION] = o.t_collision;
    out[T_TASKS] = o.t_tasks;
    out[T_QP] = o.t_qp;
    out[N_RELAXED] = static_cast<double>(o.relaxed.size());
    out[RELAXED_0] = o.relaxed.size() > 0 ? o.relaxed[0] : -1;
    out[RELAXED_1] = o.relaxed.size() > 1 ? o.relaxed[1] : -1;
    out[MIN_PAIR] = o.min_pair;
  }

  Controller controller;
  Vector out;
  RowMatrix s_;
  Vector Z_;
};

View1 view(Vector& x) { return View1(x.data(), {static_cast<size_t>(x.size())}); }

nb::ndarray<nb::numpy, double> copy_matrix(const Matrix& M) {
  auto* data = new double[static_cast<size_t>(M.size())];
  Eigen::Map<RowMatrix>(data, M.rows(), M.cols()) = M;
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  return nb::ndarray<nb::numpy, double>(data, {static_cast<size_t>(M.rows()), static_cast<size_t>(M.cols())}, owner);
}

nb::ndarray<nb::numpy, double> copy_vector(const Vector& x) {
  auto* data = new double[static_cast<size_t>(x.size())];
  std::copy(x.data(), x.data() + x.size(), data);
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  return nb::ndarray<nb::numpy, double>(data, {static_cast<size_t>(x.size())}, owner);
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "Orbit Teleop's compiled control core: the strict hierarchy of app/control/controller.py in C++";
  m.attr("OUT_FIELDS") = nb::make_tuple("status", "task_error", "momentum_residual", "min_distance",
                                        "features_visible", "level2_failed", "failed", "kinematics", "collision",
                                        "tasks", "qp", "n_relaxed", "relaxed_0", "relaxed_1", "min_pair");
  m.attr("STATUS") = nb::make_tuple("ok", "relaxed", "hold", "qp_failed");
  m.attr("RELAXATIONS") = nb::make_tuple("self_collision_rate", "acceleration_limits");
  m.attr("MODES") = nb::make_tuple("base_orientation", "visual_servoing", "reorient");
  m.attr("SOLVER") = "daqp";

  nb::class_<Core>(m, "Controller")
      .def(nb::init<const std::string&, int, Array1, Array1, Array1, Array1, double, Array1, IntArray, IntArray,
                    Array3, Array1, Array1, IntArray, const std::map<std::string, double>&, int>(),
           nb::arg("model"), nb::arg("camera_frame"), nb::arg("q_lower"), nb::arg("q_upper"), nb::arg("v_max"),
           nb::arg("a_max"), nb::arg("base_v_max"), nb::arg("q_d"), nb::arg("parent_joint"),
           nb::arg("parent_frame"), nb::arg("placement"), nb::arg("radius"), nb::arg("length"), nb::arg("pairs"),
           nb::arg("settings"), nb::arg("mode"))
      .def("step", &Core::step, nb::arg("q"), nb::arg("s").none(), nb::arg("Z").none(), nb::arg("visible").none(),
           nb::arg("hold"), "One control step: writes `v` and `out`.")
      .def_prop_rw("fail_every_solve", [](Core& c) { return c.controller.hierarchy.solver.fail_every_solve; },
                   [](Core& c, bool b) { c.controller.hierarchy.solver.fail_every_solve = b; },
                   "Tests only: every QP fails (the fallback's path), as test_fallbacks' FailingBackend.")
      .def("reset", [](Core& c) { c.controller.reset(); })
      .def_prop_ro("v", [](Core& c) { return view(c.controller.v); }, nb::rv_policy::reference_internal)
      .def_prop_ro("v_prev", [](Core& c) { return view(c.controller.v_prev); }, nb::rv_policy::reference_internal)
      .def_prop_ro("d_prev", [](Core& c) { return view(c.controller.d_prev); }, nb::rv_policy::reference_internal)
      .def_prop_ro("out", [](Core& c) { return view(c.out); }, nb::rv_policy::reference_internal)
      .def_prop_rw("has_d_prev", [](Core& c) { return c.controller.has_d_prev; },
                   [](Core& c, bool b) { c.controller.has_d_prev = b; })
      .def_prop_rw("mode", [](Core& c) { return c.controller.mode; }, [](Core& c, int m) { c.controller.mode = m; })
      .def_prop_rw("stroking", [](Core& c) { return c.controller.stroking; },
                   [](Core& c, bool b) { c.controller.stroking = b; })
      .def_prop_rw("exact_first", [](Core& c) { return c.controller.hierarchy.exact_first; },
                   [](Core& c, bool b) { c.controller.hierarchy.exact_first = b; })
      .def("set_orientation_target",
           [](Core& c, Array2 R) {
             if (R.shape(0) != 3 || R.shape(1) != 3) throw nb::value_error("R_des: 3 x 3");
             c.controller.orientation.R_des = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data());
           })
      .def("set_stroke_reference",
           [](Core& c, Array1 q_ref, Array1 v_ref) {
             const auto n = static_cast<size_t>(c.controller.model.nv - 6);
             c.controller.stroke.q_ref = vec(q_ref, n, "q_ref");
             c.controller.stroke.v_ref = vec(v_ref, n, "v_ref");
           })
      .def("set_feature_target",
           [](Core& c, nb::object s_d, nb::object s_dot_d) {
             auto& vis = c.controller.visual;
             vis.has_s_d = !s_d.is_none();
             vis.has_s_dot_d = !s_dot_d.is_none();
             if (vis.has_s_d) {
               const auto a = nb::cast<Array2>(s_d);
               vis.s_d.resize(static_cast<Eigen::Index>(a.shape(0)), 2);
               std::copy(a.data(), a.data() + a.size(), vis.s_d.data());
             }
             if (vis.has_s_dot_d) {
               const auto a = nb::cast<Array2>(s_dot_d);
               vis.s_dot_d = Eigen::Map<const Vector>(a.data(), static_cast<Eigen::Index>(a.size()));
             }
           },
           nb::arg("s_d").none(), nb::arg("s_dot_d").none())
      .def("set_gains",
           [](Core& c, double lambda, double k_posture, double k_orientation, double d_s) {
             c.controller.visual.lambda = lambda;
             c.controller.posture.k_posture = k_posture;
             c.controller.orientation.k_orientation = k_orientation;
             c.controller.collision.d_s = d_s;
           })
      .def_prop_ro("last_active", [](Core& c) { return c.controller.coll.active; },
                   "The listed pair index of each damper row at the last step (a copy: a few integers).")
      .def("last_rows",
           [](Core& c) {
             const auto& ctl = c.controller;
             return nb::make_tuple(copy_vector(ctl.res.lb), copy_vector(ctl.res.ub), copy_vector(ctl.res.h),
                                   copy_matrix(ctl.coll.G), ctl.coll.active, copy_vector(ctl.limits.lb_acc),
                                   copy_vector(ctl.limits.ub_acc), copy_vector(ctl.coll.d_all));
           },
           "The last step's bounds in force (lb, ub, h), damper rows G and their pairs, acceleration bounds and "
           "distances: copies, for displays and tests (off the control step's path).");
}
