// Dense QP through daqp's C solver (mirrors qp/daqp_backend.py):
//   min 1/2 x^T P x + q^T x  s.t.  A x = b,  G x <= h,  lb <= x <= ub,
// passed as daqp wants it: box bounds first, then the equalities (sense 5), then the inequalities, every bound
// clipped to +-1e30, default settings (daqp.solve's), solved with daqp_quadprog as daqp's Python module does.
#pragma once

#include <algorithm>
#include <vector>

#include "app/control/kinematics.hpp"

extern "C" {
#include "api.h"
}

namespace orbit {

struct QP {
  Matrix P;
  Vector q;
  RowMatrix A;
  Vector b;
  RowMatrix G;
  Vector h, lb, ub;

  void resize(Eigen::Index n, Eigen::Index m_eq, Eigen::Index m_in) {
    P.resize(n, n);
    q.resize(n);
    A.resize(m_eq, n);
    b.resize(m_eq);
    G.resize(m_in, n);
    h.resize(m_in);
    lb.resize(n);
    ub.resize(n);
  }
};

class DaqpBackend {
 public:
  DaqpBackend() { daqp_default_settings(&settings_); }

  // The solution in x; false where daqp's exit flag is below 1 or the solution is not finite.
  bool solve(const QP& qp, Vector& x) {
    constexpr double inf = 1e30;
    if (fail_every_solve) return false;
    const auto n = qp.q.size(), m_eq = qp.b.size(), m_in = qp.h.size(), m = n + m_eq + m_in;
    constraints_.resize(m_eq + m_in, n);
    constraints_.topRows(m_eq) = qp.A;
    constraints_.bottomRows(m_in) = qp.G;
    upper_.resize(m);
    lower_.resize(m);
    upper_ << qp.ub, qp.b, qp.h;
    lower_.head(n) = qp.lb;
    lower_.segment(n, m_eq) = qp.b;
    lower_.tail(m_in).setConstant(-inf);
    upper_ = upper_.cwiseMin(inf).cwiseMax(-inf);
    lower_ = lower_.cwiseMin(inf).cwiseMax(-inf);
    sense_.assign(static_cast<size_t>(m), 0);
    std::fill(sense_.begin() + n, sense_.begin() + n + m_eq, 5);
    H_ = qp.P;
    f_ = qp.q;
    x.resize(n);
    lam_.resize(m);
    DAQPProblem problem{static_cast<int>(n), static_cast<int>(m), static_cast<int>(n), H_.data(), f_.data(),
                        m_eq + m_in > 0 ? constraints_.data() : nullptr, upper_.data(), lower_.data(),
                        sense_.data(), nullptr, 0, 0};
    DAQPResult result{x.data(), lam_.data(), 0, 0, 0, 0, 0, 0, 0};
    daqp_quadprog(&result, &problem, &settings_);
    exitflag = result.exitflag;
    return result.exitflag >= 1 && x.allFinite();
  }

  int exitflag = 0;
  bool fail_every_solve = false;  // tests only: every solve fails, as test_fallbacks' FailingBackend does

 private:
  DAQPSettings settings_;
  RowMatrix constraints_;
  Matrix H_;
  Vector f_, upper_, lower_, lam_;
  std::vector<int> sense_;
};

}  // namespace orbit
