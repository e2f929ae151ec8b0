// StrictHierarchy: see hierarchy.hpp (and hierarchy.py, the reference, step for step).
#include "app/control/hierarchy.hpp"

#include <algorithm>
#include <limits>
#include <stdexcept>

namespace orbit {

namespace {

// The arrays `get` reads off each unit, one under the other (one unit: its own).
template <class Array, class Get>
const Array* stacked(const std::vector<const ConstraintRows*>& units, Get get, Array& buffer) {
  if (units.size() == 1) return get(*units[0]);
  Eigen::Index rows = 0;
  for (const auto* u : units) rows += get(*u)->rows();
  buffer.resize(rows, get(*units[0])->cols());
  rows = 0;
  for (const auto* u : units) {
    buffer.middleRows(rows, get(*u)->rows()) = *get(*u);
    rows += get(*u)->rows();
  }
  return &buffer;
}

// The bounds of every unit, intersected (one unit: its own; none: unbounded, nv).
void intersected(const std::vector<const ConstraintRows*>& units, int nv, Vector& lb, Vector& ub, const Vector*& lo,
                 const Vector*& hi) {
  if (units.size() == 1) {
    lo = units[0]->lb;
    hi = units[0]->ub;
    return;
  }
  lb.setConstant(nv, -std::numeric_limits<double>::infinity());
  ub.setConstant(nv, std::numeric_limits<double>::infinity());
  for (const auto* u : units) {
    lb = lb.cwiseMax(*u->lb);
    ub = ub.cwiseMin(*u->ub);
  }
  lo = &lb;
  hi = &ub;
}

void relaxations(const std::vector<const ConstraintRows*>& units, std::vector<int>& names) {
  names.clear();
  for (const auto* u : units)
    if (u->relaxation != NONE && std::find(names.begin(), names.end(), u->relaxation) == names.end())
      names.push_back(u->relaxation);
}

void append_new(const std::vector<int>& names, std::vector<int>& relaxed) {
  for (int r : names)
    if (std::find(relaxed.begin(), relaxed.end(), r) == relaxed.end()) relaxed.push_back(r);
}

}  // namespace

StrictHierarchy::StrictHierarchy(int nv, double eps1, double w_slack)
    : n(nv - 6), nv(nv), eps1(eps1), w_slack(w_slack), N_(Matrix::Zero(nv, nv - 6)),
      eye_(Matrix::Identity(nv - 6, nv - 6)) {
  N_.bottomRows(n).setIdentity();
}

const HardConstraints& StrictHierarchy::gather(const std::vector<ConstraintRows>& constraints) {
  eq_.clear();
  ineq_.clear();
  hard_.clear();
  soft_.clear();
  for (const auto& r : constraints) {
    if (r.kind == EQUALITY)
      eq_.push_back(&r);
    else if (r.kind == INEQUALITY)
      ineq_.push_back(&r);
    else
      (r.relaxation == NONE ? hard_ : soft_).push_back(&r);
  }
  if (eq_.empty()) throw std::invalid_argument("hierarchy: no equality rows to eliminate the base through");
  c_.A = stacked(eq_, [](const ConstraintRows& r) { return r.A; }, A_all_);
  if (ineq_.empty()) {
    G_all_.resize(0, nv);
    h_all_.resize(0);
    c_.G = &G_all_;
    c_.h = c_.h_max = &h_all_;
  } else {
    c_.G = stacked(ineq_, [](const ConstraintRows& r) { return r.G; }, G_all_);
    c_.h = stacked(ineq_, [](const ConstraintRows& r) { return r.h; }, h_all_);
    c_.h_max = stacked(ineq_, [](const ConstraintRows& r) { return r.relaxation == NONE ? r.h : r.h_max; },
                       h_max_all_);
  }
  intersected(hard_, nv, lb_all_, ub_all_, c_.lb, c_.ub);
  intersected(soft_, nv, lb_soft_, ub_soft_, c_.lb_acc, c_.ub_acc);
  relaxations(ineq_, c_.rate_relaxations);
  relaxations(soft_, c_.bound_relaxations);
  return c_;
}

void StrictHierarchy::eliminate_base(const HardConstraints& c) {
  const Eigen::Matrix<double, 6, 6> A_b = c.A->leftCols<6>();
  N_.topRows<6>() = -A_b.partialPivLu().solve(c.A->rightCols(n));
  NtN_.noalias() = N_.topRows<6>().transpose() * N_.topRows<6>();
  NtN_ += eye_;
}

void StrictHierarchy::inequalities(const HardConstraints& c, RowMatrix& G, Vector& h) const {
  const auto k = c.h->size();
  G.resize(12 + k, n);
  h.resize(12 + k);
  G.topRows<6>() = N_.topRows<6>();
  G.middleRows<6>(6) = -N_.topRows<6>();
  if (k) G.bottomRows(k).noalias() = (*c.G) * N_;
  h.head<6>() = c.ub->head<6>();
  h.segment<6>(6) = -c.lb->head<6>();
  h.tail(k) = *c.h;
}

void StrictHierarchy::reduce_task(const TaskRows& task, double eps, Matrix& P, Vector& q) const {
  if (task.joint_selector) {  // J = [0 I]: J N = I
    P = eye_ + eps * NtN_;
    q = -*task.target;
    return;
  }
  const Matrix JN = (*task.J) * N_;
  P.noalias() = JN.transpose() * JN;
  P += eps * NtN_;
  q.noalias() = -JN.transpose() * (*task.target);
}

void StrictHierarchy::level2_cost(const TaskRows& task2, double eps2, const Vector& v_prev, double mu2, Matrix& P,
                                  Vector& q) const {
  reduce_task(task2, eps2, P, q);
  if (mu2 > 0.0) {
    P += mu2 * eye_;
    q -= mu2 * v_prev.tail(n);
  }
}

bool StrictHierarchy::box(const Vector& lb, const Vector& ub, const Vector& la, const Vector& ua, Vector& lo,
                          Vector& hi) {
  bool missed = false;
  lo.resize(lb.size());
  hi.resize(lb.size());
  for (Eigen::Index i = 0; i < lb.size(); ++i) {
    lo[i] = std::max(lb[i], std::min(la[i], ub[i]));
    hi[i] = std::min(ub[i], std::max(ua[i], lb[i]));
    missed = missed || std::max(lb[i], la[i]) > std::min(ub[i], ua[i]);
  }
  return missed;
}

bool StrictHierarchy::qp_solve(const Matrix& P, const Vector& q, const RowMatrix* A, const Vector* b,
                               const RowMatrix& G, const Vector& h, const Vector& lb, const Vector& ub, Vector& x) {
  const auto m_eq = A ? A->rows() : 0;
  qp_.P = P;
  qp_.q = q;
  qp_.A.resize(m_eq, q.size());
  qp_.b.resize(m_eq);
  if (A) {
    qp_.A = *A;
    qp_.b = *b;
  }
  qp_.G = G;
  qp_.h = h;
  qp_.lb = lb;
  qp_.ub = ub;
  return backend.solve(qp_, x);
}

bool StrictHierarchy::exact(const TaskRows& task1, const TaskRows& task2, double eps2, const HardConstraints& c,
                            const Vector& v_prev, double mu2, HierarchyResult& out) {
  const auto m_eq = task1.target->size();
  qp_.resize(n, m_eq, 12 + c.h->size());
  if (box(c.lb->tail(n), c.ub->tail(n), c.lb_acc->tail(n), c.ub_acc->tail(n), qp_.lb, qp_.ub)) return false;
  inequalities(c, qp_.G, qp_.h);
  qp_.A.noalias() = (*task1.J) * N_;
  qp_.b = *task1.target;
  level2_cost(task2, eps2, v_prev, mu2, qp_.P, qp_.q);
  Vector x;
  if (!backend.solve(qp_, x)) return false;
  v_of(x, out.v);
  out.relaxed.clear();
  out.level2_ok = true;
  out.failed = false;
  out.lb = qp_.lb;
  out.ub = qp_.ub;
  out.h = *c.h;
  return true;
}

bool StrictHierarchy::solve_slack(const Matrix& P1, const Vector& q1, const HardConstraints& c, const Vector& lb,
                                  const Vector& ub, bool soften_acc, Vector& x, Vector& la, Vector& ua,
                                  Vector& d_used) {
  const Eigen::Index k = c.h->size(), m_acc = soften_acc ? n : 0, m = m_acc + k;
  const Vector red_la = c.lb_acc->tail(n), red_ua = c.ub_acc->tail(n);
  Matrix P = Matrix::Zero(n + m, n + m);
  P.topLeftCorner(n, n) = P1;
  P.bottomRightCorner(m, m).diagonal().setConstant(w_slack);
  if (soften_acc) P.bottomRightCorner(k, k) *= 1e-6;  // damper slacks nearly free up to their caps
  Vector q = Vector::Zero(n + m);
  q.head(n) = q1;
  const Eigen::Index rows = 12 + 2 * m_acc + k;
  RowMatrix G = RowMatrix::Zero(rows, n + m);
  Vector h(rows);
  G.topLeftCorner(12, n) = G_.topRows(12);
  h.head(12) = h_.head(12);
  if (soften_acc) {
    G.block(12, 0, n, n).setIdentity();
    G.block(12, n, n, n) = -Matrix::Identity(n, n);
    G.block(12 + n, 0, n, n) = -Matrix::Identity(n, n);
    G.block(12 + n, n, n, n) = -Matrix::Identity(n, n);
    h.segment(12, n) = red_ua;
    h.segment(12 + n, n) = -red_la;
  }
  G.block(12 + 2 * m_acc, 0, k, n) = G_.bottomRows(k);
  G.block(12 + 2 * m_acc, n + m_acc, k, k) = -Matrix::Identity(k, k);
  h.tail(k) = *c.h;
  Vector lo(n + m), hi(n + m);
  lo << lb, Vector::Zero(m);
  hi.head(n) = ub;
  hi.segment(n, m_acc).setConstant(std::numeric_limits<double>::infinity());
  hi.tail(k) = (*c.h_max - *c.h).cwiseMax(0.0);
  Vector sol;
  if (!qp_solve(P, q, nullptr, nullptr, G, h, lo, hi, sol)) return false;
  const Vector s = sol.tail(m).cwiseMax(0.0);
  x = sol.head(n);
  la = red_la;
  ua = red_ua;
  if (soften_acc) {
    la -= s.head(n);
    ua += s.head(n);
  }
  d_used = *c.h + s.tail(k);
  return true;
}

void StrictHierarchy::solve(const TaskRows& task1, const TaskRows* task2, double eps2,
                            const std::vector<ConstraintRows>& constraints, const Vector& v_prev, double mu, double mu2,
                            HierarchyResult& out) {
  const HardConstraints& c = gather(constraints);
  eliminate_base(c);
  if (task2 != nullptr && task1.exact_first && exact_first && exact(task1, *task2, eps2, c, v_prev, mu2, out))
    return;
  const Eigen::Index k = c.h->size();
  inequalities(c, G_, h_);
  const Vector red_lb = c.lb->tail(n), red_ub = c.ub->tail(n);
  out.relaxed.clear();
  out.level2_ok = true;
  out.failed = false;

  Vector lb, ub;
  if (box(red_lb, red_ub, c.lb_acc->tail(n), c.ub_acc->tail(n), lb, ub)) append_new(c.bound_relaxations, out.relaxed);
  Vector d_used = *c.h;
  bool d_relaxed = false;
  Matrix P1;
  Vector q1;
  reduce_task(task1, eps1, P1, q1);
  if (mu > 0.0) {
    P1 += mu * eye_;
    q1 -= mu * v_prev.tail(n);
  }
  Vector x1, la, ua;
  bool ok = qp_solve(P1, q1, nullptr, nullptr, G_, h_, lb, ub, x1);
  if (!ok && k && !c.rate_relaxations.empty()) {
    append_new(c.rate_relaxations, out.relaxed);
    ok = solve_slack(P1, q1, c, lb, ub, false, x1, la, ua, d_used);
    d_relaxed = ok;
  }
  if (!ok) {
    append_new(c.bound_relaxations, out.relaxed);
    ok = solve_slack(P1, q1, c, red_lb, red_ub, true, x1, la, ua, d_used);
    if (ok) {
      d_relaxed = true;
      lb = red_lb.cwiseMax(la);
      ub = red_ub.cwiseMin(ua);
    }
  }
  if (!ok) {
    out.level2_ok = false;
    out.failed = true;
    return;
  }
  v_of(x1, out.v);
  out.lb = lb;
  out.ub = ub;
  out.h = d_used;
  if (task2 == nullptr) return;
  const Matrix* optimality = task1.optimality ? task1.optimality : task1.J;
  RowMatrix ON;
  if (optimality)
    ON.noalias() = (*optimality) * N_;
  else
    ON = Matrix::Identity(n, n);  // a joint selector: O N = I
  Matrix P2;
  Vector q2;
  level2_cost(*task2, eps2, v_prev, mu2, P2, q2);
  Vector h2 = h_;
  if (d_relaxed) h2.tail(k) = d_used;
  const Vector b2 = ON * x1;
  Vector x2;
  if (qp_solve(P2, q2, &ON, &b2, G_, h2, lb.cwiseMin(x1), ub.cwiseMax(x1), x2))
    v_of(x2, out.v);
  else
    out.level2_ok = false;
}

}  // namespace orbit
