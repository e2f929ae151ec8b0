// The compiled control core's binding (module app.control._core): HierarchicalController of controller.py in C++,
// one call per step. It is made from its parameters (compiled.py's core_parameters: the robot, the capsules, the
// settings, each a dict), turned here into ControllerParameters in one place. Arrays cross the binding without
// copies: the step reads q, s, Z in place and writes v and the step's figures into buffers allocated once, which
// Python reads as numpy views (`v`, `out`).
#include "app/control/controller.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <algorithm>
#include <map>
#include <string>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include "app/model/binding.hpp"
#include "app/model/robot_model.hpp"

namespace nb = nanobind;
using namespace orbit;

namespace {

using orbit::model::Array1;
using Array2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using View1 = nb::ndarray<nb::numpy, double, nb::ndim<1>>;
using View2 = nb::ndarray<nb::numpy, double, nb::ndim<2>>;

// The step's figures in `out`, read by index from Python (app/control/compiled.py names them).
enum Out : int {
  STATUS, TASK_ERROR, MOMENTUM_RESIDUAL, MIN_DISTANCE, FEATURES_VISIBLE, LEVEL2_FAILED, FAILED, T_KINEMATICS,
  T_COLLISION, T_TASKS, T_QP, N_RELAXED, RELAXED_0, RELAXED_1, MIN_PAIR, OUT_SIZE
};

Vector vec(const Array1& a, size_t n, const char* name) { return orbit::model::vector_of(a, n, name); }

Vector vec(const Array1& a) { return Eigen::Map<const Vector>(a.data(), static_cast<Eigen::Index>(a.shape(0))); }

// The one place the core's parameters are read: `robot` (model text, camera_frame, q_lower, q_upper, v_max, a_max,
// base_v_max, q_d), `capsules` (capsule_arrays), `settings` (every SETTINGS name); sizes checked by name.
ControllerParameters parameters(const nb::dict& robot, const nb::dict& capsules,
                                const std::map<std::string, double>& settings) {
  using orbit::model::dict_item;
  model::JointLimits limits{vec(dict_item<Array1>(robot, "q_lower")), vec(dict_item<Array1>(robot, "q_upper")),
                            vec(dict_item<Array1>(robot, "v_max")), vec(dict_item<Array1>(robot, "a_max")),
                            dict_item<double>(robot, "base_v_max")};
  model::RobotModel r(dict_item<std::string>(robot, "model"), dict_item<pinocchio::FrameIndex>(robot, "camera_frame"),
                      std::move(limits), vec(dict_item<Array1>(robot, "q_d")));
  auto caps = orbit::model::capsules_from(capsules, r.model);
  ControllerSettings cs;
  for (const auto& [name, field] : SETTINGS) {
    const auto it = settings.find(name);
    if (it == settings.end()) throw nb::key_error(name);
    cs.*field = it->second;
  }
  return ControllerParameters{std::move(r), std::move(caps), cs};
}

RowMatrix points(const Array2& a) {
  RowMatrix m(static_cast<Eigen::Index>(a.shape(0)), 2);
  std::copy(a.data(), a.data() + a.size(), m.data());
  return m;
}

struct Core {
  Core(const nb::dict& robot, const nb::dict& capsules, const std::map<std::string, double>& settings, int mode)
      : controller(parameters(robot, capsules, settings), mode), out(Vector::Zero(OUT_SIZE)) {}

  Eigen::Map<const Vector> checked_q(const Array1& q) const {
    const auto qv = orbit::model::vector_of(q, static_cast<size_t>(controller.model().nq), "q");
    if (!qv.allFinite()) throw nb::value_error("q: not finite");
    return qv;
  }

  // Raises ValueError on a q that is not nq finite numbers (Python names it `q`).
  void step(Array1 q, nb::object s_obj, nb::object Z_obj, nb::object visible_obj, bool hold) {
    const auto qv = checked_q(q);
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

  HierarchicalController controller;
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
  std::vector<std::string> settings;
  for (const auto& [name, field] : SETTINGS) settings.emplace_back(name);
  m.attr("SETTINGS") = settings;

  nb::class_<Core>(m, "Controller")
      .def(nb::init<const nb::dict&, const nb::dict&, const std::map<std::string, double>&, int>(), nb::arg("robot"),
           nb::arg("capsules"), nb::arg("settings"), nb::arg("mode"))
      .def("step", &Core::step, nb::arg("q"), nb::arg("s").none(), nb::arg("Z").none(), nb::arg("visible").none(),
           nb::arg("hold"), "One control step: writes `v` and `out`.")
      .def_prop_rw("fail_every_solve", [](Core& c) { return c.controller.hierarchy.backend.fail_every_solve; },
                   [](Core& c, bool b) { c.controller.hierarchy.backend.fail_every_solve = b; },
                   "Tests only: every QP fails (the fallback's path), as test_fallbacks' FailingBackend.")
      .def("reset", [](Core& c) { c.controller.reset(); })
      .def("seed_targets",
           [](Core& c, Array1 q, nb::object s) {
             const auto qv = c.checked_q(q);
             if (s.is_none()) {
               c.controller.seed_targets(qv, nullptr);
               return;
             }
             const RowMatrix points_s = points(nb::cast<Array2>(s));
             c.controller.seed_targets(qv, &points_s);
           },
           nb::arg("q"), nb::arg("s").none(), "Targets where the robot is at q: the base's orientation, the features s.")
      .def_prop_ro("R_des",
                   [](Core& c) { return copy_matrix(Matrix(c.controller.orientation.R_des)); }, nb::rv_policy::move,
                   "The orientation target in force (a copy).")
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
             const auto n = static_cast<size_t>(c.controller.model().nv - 6);
             c.controller.stroke.q_ref = vec(q_ref, n, "q_ref");
             c.controller.stroke.v_ref = vec(v_ref, n, "v_ref");
           })
      .def("set_feature_target",
           [](Core& c, nb::object s_d, nb::object s_dot_d) {
             auto& vis = c.controller.visual;
             vis.has_s_d = !s_d.is_none();
             vis.has_s_dot_d = !s_dot_d.is_none();
             if (vis.has_s_d) vis.s_d = points(nb::cast<Array2>(s_d));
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
                                   copy_matrix(ctl.coll.G), ctl.coll.active, copy_vector(ctl.acceleration.lb),
                                   copy_vector(ctl.acceleration.ub), copy_vector(ctl.coll.d_all));
           },
           "The last step's bounds in force (lb, ub, h), damper rows G and their pairs, acceleration bounds and "
           "distances: copies, for displays and tests (off the control step's path).");
}
