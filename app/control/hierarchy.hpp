// StrictHierarchy (mirrors hierarchy.py): the two-level strict-priority QP over v, every hard constraint in both
// levels, the base eliminated through the momentum rows:
//   A v = 0 with A = [A_b A_j] (Ag) gives v = N v_j, N = [-A_b^-1 A_j; I] (b = 0: the robot starts at rest);
//   level 1: min ||J1 N x - t1||^2 + eps1 ||N x||^2 + mu ||x - v_prev,j||^2,   s.t. hard rows in x;
//   level 2: min ||J2 N x - t2||^2 + eps2 ||N x||^2 + mu2 ||x - v_prev,j||^2,  s.t. the same, O1 N x = O1 N x1.
// Exact first: a full-rank primary task met exactly in one QP (level 2 with J1 N x = t1). The hard constraints:
// one ConstraintRows per unit, gathered (equalities and inequalities stacked, bounds intersected, the relaxable
// ones apart). Relaxations, in order and counted under their units' names: relaxable bounds missing the box
// (widened, closed form), relaxable inequality rates (slacks capped at h_max), relaxable bounds (slacks); a level
// 1 that fails after all of them: the caller decelerates.
#pragma once

#include <vector>

#include "app/control/constraints/constraint_rows.hpp"
#include "app/control/qp/daqp_backend.hpp"
#include "app/control/tasks/task_rows.hpp"

namespace orbit {

// A step's constraint rows as the hierarchy solves them (mirrors hierarchy.py's HardConstraints).
struct HardConstraints {
  const Matrix* A = nullptr;  // the equalities, 6 x nv (momentum); b = 0: the robot starts at rest
  const Matrix* G = nullptr;  // the inequalities, K x nv
  const Vector *h = nullptr, *h_max = nullptr, *lb = nullptr, *ub = nullptr, *lb_acc = nullptr, *ub_acc = nullptr;
  std::vector<int> rate_relaxations, bound_relaxations;  // the Relaxation names of the relaxable units
};

struct HierarchyResult {
  Vector v;
  std::vector<int> relaxed;
  bool level2_ok = true, failed = false;
  Vector lb, ub, h;  // joint velocity bounds and damper right-hand sides in force at the solution
};

class StrictHierarchy {
 public:
  StrictHierarchy(int nv, double eps1 = 1e-4, double w_slack = 1e4);

  void solve(const TaskRows& task1, const TaskRows* task2, double eps2, const std::vector<ConstraintRows>& constraints,
             const Vector& v_prev, double mu, double mu2, HierarchyResult& out);

  int n, nv;
  double eps1, w_slack;
  bool exact_first = true;
  DaqpBackend backend;

 private:
  // With one unit of a form, its arrays are used as they are; several are stacked (intersected) into buffers.
  const HardConstraints& gather(const std::vector<ConstraintRows>& constraints);
  void eliminate_base(const HardConstraints& c);
  void inequalities(const HardConstraints& c, RowMatrix& G, Vector& h) const;
  void reduce_task(const TaskRows& task, double eps, Matrix& P, Vector& q) const;
  void level2_cost(const TaskRows& task2, double eps2, const Vector& v_prev, double mu2, Matrix& P, Vector& q) const;
  bool exact(const TaskRows& task1, const TaskRows& task2, double eps2, const HardConstraints& c,
             const Vector& v_prev, double mu2, HierarchyResult& out);
  bool solve_slack(const Matrix& P1, const Vector& q1, const HardConstraints& c, const Vector& lb, const Vector& ub,
                   bool soften_acc, Vector& x, Vector& la, Vector& ua, Vector& d_used);
  void v_of(const Vector& x, Vector& v) const { v.noalias() = N_ * x; }
  static bool box(const Vector& lb, const Vector& ub, const Vector& la, const Vector& ua, Vector& lo, Vector& hi);
  // One QP: the fixed rows [F; D] and every bound; no equalities when A is empty.
  bool qp_solve(const Matrix& P, const Vector& q, const RowMatrix* A, const Vector* b, const RowMatrix& G,
                const Vector& h, const Vector& lb, const Vector& ub, Vector& x);

  HardConstraints c_;
  std::vector<const ConstraintRows*> eq_, ineq_, hard_, soft_;
  Matrix A_all_, G_all_;
  Vector h_all_, h_max_all_, lb_all_, ub_all_, lb_soft_, ub_soft_;
  Matrix N_;  // nv x n
  Matrix NtN_, eye_;
  RowMatrix G_;  // [F; D]: base bounds (12 rows), then dampers
  Vector h_;
  QP qp_;
};

}  // namespace orbit
