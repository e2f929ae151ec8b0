// The planner's compiled model (module app.planner._planner_core): the reduced model's knots (reduced.hpp) in one
// Crocoddyl shooting problem solved by BoxFDDP, one call per solve with the GIL released. Made from the robot's
// model text, the capsules (capsule_arrays), the planned joints, the limits and weights (planner.py's
// compiled_parameters names them); `knot` evaluates one knot for the tests that hold it equal to model.py.
#include "app/planner/reduced.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <cmath>
#include <exception>
#include <map>
#include <string>

#include <crocoddyl/core/optctrl/shooting.hpp>
#include <crocoddyl/core/solvers/box-fddp.hpp>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/string.h>

#include "app/model/binding.hpp"
#include "app/planner/image_goal.hpp"
#include "app/model/robot_model.hpp"

namespace nb = nanobind;
using namespace orbit::planner;
using orbit::model::Array1;
using orbit::model::dict_item;

namespace {

using Array2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Ints = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Out = nb::ndarray<nb::numpy, double>;

Vector vec(const Array1& a) { return Eigen::Map<const Vector>(a.data(), static_cast<Eigen::Index>(a.shape(0))); }

Vector vec(const Array1& a, std::size_t n, const char* name) { return orbit::model::vector_of(a, n, name); }

Out owned(const double* src, std::size_t rows, std::size_t cols, bool matrix) {
  auto* data = new double[rows * cols];
  std::copy(src, src + rows * cols, data);
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  if (!matrix) return Out(data, {rows}, owner);
  return Out(data, {rows, cols}, owner);
}

Out out_vector(const Vector& x) { return owned(x.data(), static_cast<std::size_t>(x.size()), 1, false); }

Out out_matrix(const Matrix& M) {
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> R = M;
  return owned(R.data(), static_cast<std::size_t>(R.rows()), static_cast<std::size_t>(R.cols()), true);
}

double weight(const std::map<std::string, double>& w, const char* key) {
  const auto it = w.find(key);
  if (it == w.end()) throw nb::key_error(key);
  return it->second;
}

// A name of its own: nanobind tells bound types apart by their type_info name, and the control core binds an
// anonymous-namespace `Core` too.
struct PlannerCore {
  PlannerCore(const nb::dict& robot, const nb::dict& capsules, Ints planned, const nb::dict& bounds,
       const std::map<std::string, double>& weights, int knots, double knot_dt) {
    pinocchio::Model model = orbit::model::load_model(dict_item<std::string>(robot, "model"));
    auto caps = orbit::model::capsules_from(capsules, model);
    const std::size_t n = static_cast<std::size_t>(model.nv - 6);
    std::vector<int> P(planned.data(), planned.data() + planned.shape(0));
    const std::size_t m = P.size();
    if (m == 0) throw nb::value_error("planned: at least one joint");
    if (knots < 2 || !(knot_dt > 0.0)) throw nb::value_error("knots >= 2 and knot_dt > 0");
    const Vector q_joints = vec(dict_item<Array1>(robot, "q_joints"), n, "q_joints");
    shared = std::make_shared<Shared>();
    shared->kin = std::make_shared<ReducedKinematics>(std::move(model), std::move(caps), std::move(P), q_joints);
    shared->bounds = Bounds{vec(dict_item<Array1>(bounds, "q_lower"), m, "q_lower"),
                            vec(dict_item<Array1>(bounds, "q_upper"), m, "q_upper"),
                            vec(dict_item<Array1>(bounds, "v_limit"), m, "v_limit"),
                            vec(dict_item<Array1>(bounds, "a_limit"), m, "a_limit"),
                            vec(dict_item<Array1>(bounds, "theta_d"), m, "theta_d"), dict_item<double>(bounds, "d_min")};
    shared->weights = Weights{weight(weights, "w_attitude"), weight(weights, "w_attitude_terminal"),
                              weight(weights, "w_accel"),    weight(weights, "w_velocity"),
                              weight(weights, "w_velocity_terminal"), weight(weights, "w_posture"),
                              weight(weights, "w_limits"),   weight(weights, "w_speed"),
                              weight(weights, "w_collision")};
    std::vector<std::shared_ptr<crocoddyl::ActionModelAbstract>> running;
    for (int k = 0; k < knots; ++k) running.push_back(std::make_shared<ReorientAction>(shared, knot_dt, false));
    terminal = std::make_shared<ReorientAction>(shared, knot_dt, true);
    runner = std::make_shared<ReorientAction>(shared, knot_dt, false);
    problem = std::make_shared<crocoddyl::ShootingProblem>(Vector::Zero(nx()), running, terminal);
    solver = std::make_unique<crocoddyl::SolverBoxFDDP>(problem);
  }

  Eigen::Index nx() const { return static_cast<Eigen::Index>(3 + 2 * shared->kin->m()); }
  std::size_t m() const { return shared->kin->m(); }

  void set_goal(Array1 phi_goal, double posture_goal, double posture_terminal) {
    if (!(posture_goal >= 0.0) || !(posture_terminal >= 0.0)) throw nb::value_error("posture weights: >= 0");
    shared->phi_goal = vec(phi_goal, 3, "phi_goal");
    shared->posture_goal = posture_goal;
    shared->posture_terminal = posture_terminal;
  }

  void set_held(Array1 q_joints) { shared->kin->set_held(vec(q_joints)); }

  // From x0, the guess rolled out under the policy u_k = clip(us_k - K_k (x_k - xs_k), +-a_limit) (K: knots*m x nx,
  // zero for the controls alone): every FDDP iterate is a rollout. At most `iterations`, from the regularization
  // `init_reg`: (xs, us, K, iterations, cost, converged, error, closest pair per knot, final regularization, iterates
  // undone); error "" unless the solver threw. `d_guard` finite: guarded, as planner.py's _solve (iterate by
  // iterate; an iterate that brings a pair under d_guard is undone, the regularization raised tenfold; a guess that
  // does not keep d_guard is returned untouched).
  nb::tuple solve(Array1 x0, Array2 us_in, Array2 xs_in, Array2 K_in, int iterations, double th_stop,
                  double init_reg, double d_guard) {
    const std::size_t N = problem->get_T(), mm = m(), nxx = static_cast<std::size_t>(nx());
    if (us_in.shape(0) != N || us_in.shape(1) != mm) throw nb::value_error("us: knots x planned joints");
    if (xs_in.shape(0) != N || xs_in.shape(1) != nxx) throw nb::value_error("xs: knots x nx");
    if (K_in.shape(0) != N * mm || K_in.shape(1) != nxx) throw nb::value_error("K: knots * planned joints x nx");
    const Vector x = vec(x0, nxx, "x0");
    std::vector<Vector> us(N), xs(N + 1);
    const Vector& lim = shared->bounds.a_limit;
    bool converged = false;
    std::string error;
    Matrix X, U, K;
    Vector d_min;
    std::size_t spent = 0, undone = 0;
    double cost = NAN, reg = init_reg;
    {
      nb::gil_scoped_release release;
      xs[0] = x;
      for (std::size_t k = 0; k < N; ++k) {
        const Eigen::Map<const Vector> u_ff(us_in.data() + k * mm, static_cast<Eigen::Index>(mm));
        const Eigen::Map<const Vector> x_ref(xs_in.data() + k * nxx, static_cast<Eigen::Index>(nxx));
        const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Kk(
            K_in.data() + k * mm * nxx, static_cast<Eigen::Index>(mm), static_cast<Eigen::Index>(nxx));
        us[k] = (u_ff - Kk * (xs[k] - x_ref)).cwiseMax(-lim).cwiseMin(lim);
        xs[k + 1].resize(static_cast<Eigen::Index>(nxx));
        runner->step(xs[k], us[k], xs[k + 1]);
      }
      std::vector<Vector> kept_x = xs, kept_u = us;
      std::vector<Matrix> kept_K(N);
      for (std::size_t k = 0; k < N; ++k) {
        kept_K[k] = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            K_in.data() + k * mm * nxx, static_cast<Eigen::Index>(mm), static_cast<Eigen::Index>(nxx));
      }
      const bool guarded = std::isfinite(d_guard);
      try {
        problem->set_x0(x);
        solver->set_th_stop(th_stop);
        if (!guarded) {
          converged = solver->solve(xs, us, static_cast<std::size_t>(iterations), true, init_reg);
        } else {
          cost = problem->calc(kept_x, kept_u);
          double d_kept = closest(kept_x);
          for (int i = 0; i < iterations && !converged && d_kept >= d_guard; ++i) {
            const bool done = solver->solve(kept_x, kept_u, 1, true, reg);
            ++spent;
            const double d = closest(solver->get_xs());
            if (d < d_guard) {
              reg = std::min(10.0 * std::max(reg, solver->get_preg()), solver->get_reg_max());
              ++undone;
              continue;
            }
            converged = done;
            kept_x = solver->get_xs();
            kept_u = solver->get_us();
            kept_K.assign(solver->get_K().begin(), solver->get_K().end());
            cost = solver->get_cost();
            reg = solver->get_preg();
            d_kept = d;
          }
        }
      } catch (const std::exception& e) {
        error = e.what();
      }
      if (!guarded) {  // where the solver stopped, thrown or not
        kept_x = solver->get_xs();
        kept_u = solver->get_us();
        kept_K.assign(solver->get_K().begin(), solver->get_K().end());
        spent = solver->get_iter();
        cost = solver->get_cost();
        reg = solver->get_preg();
      }
      const auto& sx = kept_x;
      const auto& su = kept_u;
      const auto& sK = kept_K;
      X.resize(static_cast<Eigen::Index>(N + 1), nx());
      U.resize(static_cast<Eigen::Index>(N), static_cast<Eigen::Index>(mm));
      K.resize(static_cast<Eigen::Index>(N * mm), nx());
      d_min.resize(static_cast<Eigen::Index>(N + 1));
      for (std::size_t k = 0; k <= N; ++k) {
        X.row(static_cast<Eigen::Index>(k)) = sx[k].transpose();
        if (k < N) {
          U.row(static_cast<Eigen::Index>(k)) = su[k].transpose();
          K.middleRows(static_cast<Eigen::Index>(k * mm), static_cast<Eigen::Index>(mm)) = sK[k];
        }
        d_min[static_cast<Eigen::Index>(k)] =
            sx[k].allFinite() ? shared->kin->distances(sx[k].segment(3, static_cast<Eigen::Index>(mm))).minCoeff()
                              : -INFINITY;
      }
    }
    return nb::make_tuple(out_matrix(X), out_matrix(U), out_matrix(K), spent, cost, converged, error,
                          out_vector(d_min), reg, undone);
  }

  double closest(const std::vector<Vector>& X) const {
    const Eigen::Index mm = static_cast<Eigen::Index>(m());
    double d = INFINITY;
    for (const auto& x : X) {
      d = std::min(d, x.allFinite() ? shared->kin->distances(x.segment(3, mm)).minCoeff() : -INFINITY);
    }
    return d;
  }

  // One knot at (x, u): u None is the knot without motion (as the terminal one). A dict of calc's and calcDiff's
  // results.
  nb::dict knot(Array1 x_in, nb::object u_obj, bool terminal_knot) {
    auto mdl = terminal_knot ? terminal : runner;
    auto data = mdl->createData();
    const Vector x = vec(x_in, static_cast<std::size_t>(nx()), "x");
    nb::dict out;
    if (u_obj.is_none() || terminal_knot) {
      mdl->calc(data, x);
      mdl->calcDiff(data, x);
    } else {
      const Vector u = vec(nb::cast<Array1>(u_obj), m(), "u");
      mdl->calc(data, x, u);
      mdl->calcDiff(data, x, u);
      out["Fx"] = out_matrix(data->Fx);
      out["Fu"] = out_matrix(data->Fu);
      out["Lu"] = out_vector(data->Lu);
      out["Luu"] = out_matrix(data->Luu);
      out["Lxu"] = out_matrix(data->Lxu);
    }
    out["xnext"] = out_vector(data->xnext);
    out["cost"] = data->cost;
    out["Lx"] = out_vector(data->Lx);
    out["Lxx"] = out_matrix(data->Lxx);
    return out;
  }

  Out distances(Array1 theta) { return out_vector(shared->kin->distances(vec(theta, m(), "theta"))); }

  Out omega(Array1 theta, Array1 w) {
    return out_vector(Vector(shared->kin->omega(vec(theta, m(), "theta"), vec(w, m(), "w"))));
  }

  std::shared_ptr<Shared> shared;
  std::shared_ptr<ReorientAction> terminal, runner;
  std::shared_ptr<crocoddyl::ShootingProblem> problem;
  std::unique_ptr<crocoddyl::SolverBoxFDDP> solver;
};

Eigen::MatrixXd matrix_of(const Array2& a, std::size_t cols, const char* name) {
  if (a.shape(1) != cols) throw nb::value_error((std::string(name) + ": wrong number of columns").c_str());
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      a.data(), static_cast<Eigen::Index>(a.shape(0)), static_cast<Eigen::Index>(cols));
}

nb::tuple image_goal_binding(Array2 R_now, Array1 com, Array1 r, Array2 bRc, Array2 points, Array2 s_d) {
  const Eigen::MatrixXd P = matrix_of(points, 3, "points"), S = matrix_of(s_d, 2, "s_d");
  if (P.rows() != S.rows() || P.rows() == 0) throw nb::value_error("points and s_d: one row per feature");
  if (R_now.shape(0) != 3 || bRc.shape(0) != 3) throw nb::value_error("R_now, bRc: 3 x 3");
  ImageGoalResult out;
  {
    const Eigen::Matrix3d Rn = matrix_of(R_now, 3, "R_now"), B = matrix_of(bRc, 3, "bRc");
    const Eigen::Vector3d c = vec(com, 3, "com"), rr = vec(r, 3, "r");
    nb::gil_scoped_release release;
    out = image_goal(Rn, c, rr, B, P, S);
  }
  return nb::make_tuple(out_matrix(out.R), out.residual, out.turn);
}

}  // namespace

NB_MODULE(_planner_core, m) {
  m.doc() = "Orbit Teleop's compiled planner: the reduced model of app/planner/model.py in C++, solved by BoxFDDP";
  m.attr("WEIGHTS") = nb::make_tuple("w_attitude", "w_attitude_terminal", "w_accel", "w_velocity",
                                     "w_velocity_terminal", "w_posture", "w_limits", "w_speed", "w_collision");
  nb::class_<PlannerCore>(m, "Planner")
      .def(nb::init<const nb::dict&, const nb::dict&, Ints, const nb::dict&, const std::map<std::string, double>&, int,
                    double>(),
           nb::arg("robot"), nb::arg("capsules"), nb::arg("planned"), nb::arg("bounds"), nb::arg("weights"),
           nb::arg("knots"), nb::arg("knot_dt"))
      .def("set_goal", &PlannerCore::set_goal, nb::arg("phi_goal"), nb::arg("posture_goal") = 0.0,
           nb::arg("posture_terminal") = 0.0,
           "The goal in the chart: R_goal = R_ref exp3(phi_goal); the posture weights added for it (running, "
           "terminal).")
      .def("set_held", &PlannerCore::set_held, nb::arg("q_joints"), "The joints that are not planned (all n joints).")
      .def("solve", &PlannerCore::solve, nb::arg("x0"), nb::arg("us"), nb::arg("xs"), nb::arg("K"),
           nb::arg("iterations"), nb::arg("th_stop"), nb::arg("init_reg") = 1e-9,
           nb::arg("d_guard") = -INFINITY)
      .def("knot", &PlannerCore::knot, nb::arg("x"), nb::arg("u").none(), nb::arg("terminal"))
      .def("distances", &PlannerCore::distances, nb::arg("theta"))
      .def("omega", &PlannerCore::omega, nb::arg("theta"), nb::arg("w"));
  m.def("image_goal", &image_goal_binding, nb::arg("R_now"), nb::arg("com"), nb::arg("r"), nb::arg("bRc"),
        nb::arg("points"), nb::arg("s_d"),
        "The attitude an image target asks for (image_goal.py): (R, residual, turn).");
}
