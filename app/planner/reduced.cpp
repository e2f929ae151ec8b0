#include "app/planner/reduced.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <pinocchio/algorithm/centroidal.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial/explog.hpp>

namespace orbit::planner {

namespace {

// capsules.py's segment_closest_points (Ericson 5.1.9), clamped alike, for one pair.
void closest_parameters(const Vector3& a0, const Vector3& a1, const Vector3& b0, const Vector3& b1, double& s,
                        double& t) {
  const Vector3 d1 = a1 - a0, d2 = b1 - b0, r = a0 - b0;
  const double a = d1.dot(d1), e = d2.dot(d2), f = d2.dot(r), c = d1.dot(r), b = d1.dot(d2);
  const double a_safe = std::max(a, 1e-12), e_safe = std::max(e, 1e-12);
  const double denom = std::max(a * e - b * b, 1e-12 * a_safe * e_safe);
  s = std::clamp((b * f - c * e) / denom, 0.0, 1.0);
  t = (b * s + f) / e_safe;
  if (t < 0.0)
    s = std::clamp(-c / a_safe, 0.0, 1.0);
  else if (t > 1.0)
    s = std::clamp((b - c) / a_safe, 0.0, 1.0);
  t = std::clamp(t, 0.0, 1.0);
}

}  // namespace

ReducedKinematics::ReducedKinematics(pinocchio::Model model, model::CapsuleSet capsules, std::vector<int> planned,
                                     const Vector& q_joints)
    : model_(std::move(model)), data_(model_), capsules_(std::move(capsules)), planned_(std::move(planned)) {
  capsules_.check(model_);
  const int n = model_.nv - 6;
  for (int j : planned_)
    if (j < 0 || j >= n) throw std::invalid_argument("planned: a joint index beyond the model's joints");
  q_ = pinocchio::neutral(model_);
  set_held(q_joints);
  v_ = Vector::Zero(model_.nv);
  support_ = Matrix::Zero(model_.njoints, static_cast<Eigen::Index>(m()));
  for (int j = 1; j < model_.njoints; ++j)
    for (auto k : model_.supports[j])
      for (std::size_t c = 0; c < m(); ++c)
        if (k > 0 && model_.idx_vs[k] == 6 + planned_[c]) support_(j, static_cast<Eigen::Index>(c)) = 1.0;
  for (int c : planned_)
    for (int j = 1; j < model_.njoints; ++j)
      if (model_.idx_vs[static_cast<std::size_t>(j)] == 6 + c && model_.nvs[static_cast<std::size_t>(j)] == 1)
        planned_joint_.push_back(static_cast<pinocchio::JointIndex>(j));
  if (planned_joint_.size() != planned_.size()) throw std::invalid_argument("planned: joints of one dof each");
  ov_.assign(static_cast<std::size_t>(model_.njoints), pinocchio::Motion::Zero());
  h_sub_.assign(static_cast<std::size_t>(model_.njoints), pinocchio::Force::Zero());
  const std::size_t K = capsules_.size(), P = pairs();
  a_.resize(K);
  b_.resize(K);
  d_ = Vector::Zero(static_cast<Eigen::Index>(P));
  p_i_.resize(P);
  p_j_.resize(P);
  n_.resize(P);
}

void ReducedKinematics::set_held(const Eigen::Ref<const Vector>& q_joints) {
  if (q_joints.size() != model_.nq - 7) throw std::invalid_argument("q_joints: one value per joint");
  q_.tail(model_.nq - 7) = q_joints;
}

void ReducedKinematics::configure(const Eigen::Ref<const Vector>& theta) {
  for (std::size_t c = 0; c < m(); ++c) q_[7 + planned_[c]] = theta[static_cast<Eigen::Index>(c)];
}

Vector3 ReducedKinematics::omega(const Eigen::Ref<const Vector>& theta, const Eigen::Ref<const Vector>& w) {
  configure(theta);
  const Matrix& Ag = pinocchio::computeCentroidalMap(model_, data_, q_);
  Eigen::Matrix<double, 6, 1> hj = Eigen::Matrix<double, 6, 1>::Zero();
  for (std::size_t c = 0; c < m(); ++c) hj += Ag.col(6 + planned_[c]) * w[static_cast<Eigen::Index>(c)];
  const Eigen::Matrix<double, 6, 6> Ab = Ag.leftCols<6>();
  return -(Ab.partialPivLu().solve(hj)).tail<3>();
}

void ReducedKinematics::omega_derivatives(const Eigen::Ref<const Vector>& theta, const Eigen::Ref<const Vector>& w,
                                          Vector3& omega, Eigen::Matrix<double, 3, Eigen::Dynamic>& d_theta,
                                          Eigen::Matrix<double, 3, Eigen::Dynamic>& d_w) {
  // At fixed v, d(Ag v)/dq_k for a joint k of world axis S_k (a twist) moves k's subtree rigidly about S_k: its
  // momentum about the world origin changes by S_k x* h_sub(k) - Ycrb_k (S_k x v_parent(k)) (h_sub: the subtree's
  // momentum, Ycrb_k its composite inertia, both world; v_parent: the parent body's world twist). About the CoM,
  // dL_G = dL_O - c x dp (the c-derivative term multiplies p = 0). Then d v_b/d theta = -A_b^-1 dh_G.
  configure(theta);
  const Eigen::Index mm = static_cast<Eigen::Index>(m());
  const Matrix& Ag = pinocchio::computeCentroidalMap(model_, data_, q_);  // also data_.J (world), oYcrb, oMi
  Eigen::Matrix<double, 6, Eigen::Dynamic> Aj(6, mm);
  for (Eigen::Index c = 0; c < mm; ++c) Aj.col(c) = Ag.col(6 + planned_[static_cast<std::size_t>(c)]);
  const Eigen::Matrix<double, 6, 6> Ab = Ag.leftCols<6>();
  const auto lu = Ab.partialPivLu();
  const Eigen::Matrix<double, 6, 1> vb = -lu.solve(Aj * w);
  v_.setZero();
  v_.head<6>() = vb;
  for (Eigen::Index c = 0; c < mm; ++c) v_[6 + planned_[static_cast<std::size_t>(c)]] = w[c];
  const int nj = model_.njoints;
  for (int i = 1; i < nj; ++i) {
    const auto parent = model_.parents[static_cast<std::size_t>(i)];
    const int iv = model_.idx_vs[static_cast<std::size_t>(i)], nv = model_.nvs[static_cast<std::size_t>(i)];
    ov_[static_cast<std::size_t>(i)] = ov_[parent];
    ov_[static_cast<std::size_t>(i)].toVector().noalias() += data_.J.middleCols(iv, nv) * v_.segment(iv, nv);
  }
  for (int i = 1; i < nj; ++i)
    h_sub_[static_cast<std::size_t>(i)] =
        data_.oMi[static_cast<std::size_t>(i)].act(model_.inertias[static_cast<std::size_t>(i)]) *
        ov_[static_cast<std::size_t>(i)];
  for (int i = nj - 1; i > 1; --i) h_sub_[model_.parents[static_cast<std::size_t>(i)]] += h_sub_[static_cast<std::size_t>(i)];
  const Vector3 com = data_.com[0];
  Eigen::Matrix<double, 6, Eigen::Dynamic> dh(6, mm);
  for (Eigen::Index c = 0; c < mm; ++c) {
    const auto k = planned_joint_[static_cast<std::size_t>(c)];
    const pinocchio::Motion S(data_.J.col(6 + planned_[static_cast<std::size_t>(c)]));
    const pinocchio::Force f = S.cross(h_sub_[k]) - data_.oYcrb[k] * S.cross(ov_[model_.parents[k]]);
    dh.col(c).head<3>() = f.linear();
    dh.col(c).tail<3>() = f.angular() - com.cross(f.linear());
  }
  omega = vb.tail<3>();
  d_theta = -(lu.solve(dh)).bottomRows<3>();
  d_w = -(lu.solve(Aj)).bottomRows<3>();
}

void ReducedKinematics::pair_distances() {
  for (std::size_t k = 0; k < capsules_.size(); ++k) {
    const pinocchio::SE3 oMc = data_.oMi[capsules_.joint[k]] * capsules_.jMc[k];
    const Vector3 half(0.0, 0.0, 0.5 * capsules_.length[k]);
    a_[k] = oMc.act(Vector3(-half));
    b_[k] = oMc.act(half);
  }
  for (std::size_t p = 0; p < pairs(); ++p) {
    const auto [i, j] = capsules_.pairs[p];
    double s = 0.0, t = 0.0;
    closest_parameters(a_[i], b_[i], a_[j], b_[j], s, t);
    const Vector3 ci = a_[i] + s * (b_[i] - a_[i]), cj = a_[j] + t * (b_[j] - a_[j]);
    const Vector3 delta = cj - ci;
    const double dist = delta.norm();
    n_[p] = dist > 1e-12 ? Vector3(delta / dist) : Vector3(0.0, 0.0, 1.0);
    const double ri = capsules_.radius[i], rj = capsules_.radius[j];
    d_[static_cast<Eigen::Index>(p)] = dist - ri - rj;
    p_i_[p] = ci + ri * n_[p];
    p_j_[p] = cj - rj * n_[p];
  }
}

const Vector& ReducedKinematics::distances(const Eigen::Ref<const Vector>& theta) {
  configure(theta);
  pinocchio::forwardKinematics(model_, data_, q_);
  pair_distances();
  return d_;
}

void ReducedKinematics::distance_derivatives(const Eigen::Ref<const Vector>& theta, double below, Vector& d,
                                             Matrix& J) {
  configure(theta);
  pinocchio::computeJointJacobians(model_, data_, q_);  // also oMi
  pair_distances();
  d = d_;
  const Eigen::Index mm = static_cast<Eigen::Index>(m());
  J.setZero(static_cast<Eigen::Index>(pairs()), mm);
  Eigen::Matrix<double, 1, 6> row_i, row_j;
  for (std::size_t p = 0; p < pairs(); ++p) {
    if (d_[static_cast<Eigen::Index>(p)] >= below) continue;
    const auto [ci, cj] = capsules_.pairs[p];
    const auto ji = capsules_.joint[ci], jj = capsules_.joint[cj];
    row_i << n_[p].transpose(), p_i_[p].cross(n_[p]).transpose();
    row_j << n_[p].transpose(), p_j_[p].cross(n_[p]).transpose();
    for (Eigen::Index c = 0; c < mm; ++c) {
      const auto col = data_.J.col(6 + planned_[static_cast<std::size_t>(c)]);
      J(static_cast<Eigen::Index>(p), c) = support_(jj, c) * row_j.dot(col) - support_(ji, c) * row_i.dot(col);
    }
  }
}

// --- the action model ------------------------------------------------------------------------------------------

ReorientAction::ReorientAction(std::shared_ptr<Shared> shared, double h, bool terminal)
    : Base(std::make_shared<crocoddyl::StateVectorTpl<double>>(3 + 2 * shared->kin->m()), shared->kin->m(), 0),
      s_(std::move(shared)), h_(terminal ? 0.0 : h), scale_(terminal ? 1.0 : h), terminal_(terminal),
      m_(s_->kin->m()) {
  set_u_lb(-s_->bounds.a_limit);
  set_u_ub(s_->bounds.a_limit);
}

std::shared_ptr<crocoddyl::ActionModelBase> ReorientAction::cloneAsDouble() const {
  return std::make_shared<ReorientAction>(*this);
}

std::shared_ptr<crocoddyl::ActionModelBase> ReorientAction::cloneAsFloat() const {
  throw std::logic_error("ReorientAction: double only");
}

#ifdef CROCODDYL_WITH_CODEGEN
std::shared_ptr<crocoddyl::ActionModelBase> ReorientAction::cloneAsADDouble() const {
  throw std::logic_error("ReorientAction: double only");
}
#endif

void ReorientAction::midpoint(const Eigen::Ref<const Vector>& x, const Eigen::Ref<const Vector>& u,
                              Vector& theta_m, Vector& w_m) const {
  const Eigen::Index m = static_cast<Eigen::Index>(m_);
  const double h = h_;
  const auto theta = x.segment(3, m), w = x.tail(m);
  theta_m = theta + w * (h / 2) + u * (h * h / 8);
  w_m = w + u * (h / 2);
}

void ReorientAction::step(const Eigen::Ref<const Vector>& x, const Eigen::Ref<const Vector>& u,
                          Eigen::Ref<Vector> x_next) const {
  const Eigen::Index m = static_cast<Eigen::Index>(m_);
  const double h = h_;
  const auto phi = x.head<3>();
  const auto theta = x.segment(3, m), w = x.tail(m);
  Vector theta_m, w_m;
  midpoint(x, u, theta_m, w_m);
  const Vector3 Omega = h * s_->kin->omega(theta_m, w_m);
  x_next.head<3>() = pinocchio::log3(Matrix3(pinocchio::exp3(phi) * pinocchio::exp3(Omega)));
  x_next.segment(3, m) = theta + w * h + u * (h * h / 2);
  x_next.tail(m) = w + u * h;
}

namespace {

double outside(double x, double lower, double upper) { return std::min(x - lower, 0.0) + std::max(x - upper, 0.0); }

}  // namespace

double ReorientAction::cost(const Eigen::Ref<const Vector>& x, const Vector* u) const {
  const Eigen::Index m = static_cast<Eigen::Index>(m_);
  const Weights& W = s_->weights;
  const Bounds& B = s_->bounds;
  const auto phi = x.head<3>();
  const auto theta = x.segment(3, m), w = x.tail(m);
  const double w_att = terminal_ ? W.attitude_terminal : W.attitude;
  const double w_vel = terminal_ ? W.velocity_terminal : W.velocity;
  const double w_acc = terminal_ ? 0.0 : W.accel;
  const double w_pos = W.posture + (terminal_ ? s_->posture_terminal : s_->posture_goal);
  const Vector3 r_att = phi - s_->phi_goal;
  double c = w_att * r_att.squaredNorm() + w_vel * w.squaredNorm() + w_pos * (theta - B.theta_d).squaredNorm();
  if (u != nullptr) c += w_acc * u->squaredNorm();
  for (Eigen::Index i = 0; i < m; ++i) {
    const double rl = outside(theta[i], B.q_lower[i], B.q_upper[i]);
    const double rs = outside(w[i], -B.v_limit[i], B.v_limit[i]);
    c += W.limits * rl * rl + W.speed * rs * rs;
  }
  const Vector& d = s_->kin->distances(theta);
  for (Eigen::Index p = 0; p < d.size(); ++p) {
    const double r = std::min(d[p] - B.d_min, 0.0);
    c += W.collision * r * r;
  }
  return 0.5 * scale_ * c;
}

void ReorientAction::calc(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x,
                          const Eigen::Ref<const Vector>& u) {
  if (terminal_) {
    calc(data, x);
    return;
  }
  step(x, u, data->xnext);
  const Vector uu = u;
  data->cost = cost(x, &uu);
}

void ReorientAction::calc(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x) {
  data->xnext = x;
  data->cost = cost(x, nullptr);
}

void ReorientAction::cost_derivatives(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x,
                                      const Vector* u) const {
  const Eigen::Index m = static_cast<Eigen::Index>(m_);
  const Weights& W = s_->weights;
  const Bounds& B = s_->bounds;
  const double sc = scale_;
  const auto phi = x.head<3>();
  const auto theta = x.segment(3, m), w = x.tail(m);
  const double w_att = terminal_ ? W.attitude_terminal : W.attitude;
  const double w_vel = terminal_ ? W.velocity_terminal : W.velocity;
  const double w_pos = W.posture + (terminal_ ? s_->posture_terminal : s_->posture_goal);
  data->Lx.setZero();
  data->Lxx.setZero();
  data->Lxu.setZero();
  data->Lx.head<3>() = sc * w_att * (phi - s_->phi_goal);
  data->Lxx.topLeftCorner<3, 3>().diagonal().setConstant(sc * w_att);
  auto Lt = data->Lx.segment(3, m);
  auto Lw = data->Lx.tail(m);
  Lt = sc * w_pos * (theta - B.theta_d);
  Lw = sc * w_vel * w;
  for (Eigen::Index i = 0; i < m; ++i) {
    double htt = sc * w_pos, hww = sc * w_vel;
    const double rl = outside(theta[i], B.q_lower[i], B.q_upper[i]);
    const double rs = outside(w[i], -B.v_limit[i], B.v_limit[i]);
    if (theta[i] < B.q_lower[i] || theta[i] > B.q_upper[i]) {
      Lt[i] += sc * W.limits * rl;
      htt += sc * W.limits;
    }
    if (w[i] < -B.v_limit[i] || w[i] > B.v_limit[i]) {
      Lw[i] += sc * W.speed * rs;
      hww += sc * W.speed;
    }
    data->Lxx(3 + i, 3 + i) = htt;
    data->Lxx(3 + m + i, 3 + m + i) = hww;
  }
  Vector d;
  Matrix Jd;
  s_->kin->distance_derivatives(theta, B.d_min, d, Jd);
  for (Eigen::Index p = 0; p < d.size(); ++p) {
    if (d[p] >= B.d_min) continue;
    const double r = d[p] - B.d_min;
    Lt += (sc * W.collision * r) * Jd.row(p).transpose();
    data->Lxx.block(3, 3, m, m).noalias() += (sc * W.collision) * Jd.row(p).transpose() * Jd.row(p);
  }
  if (u != nullptr) {
    data->Lu = sc * W.accel * (*u);
    data->Luu.setZero();
    data->Luu.diagonal().setConstant(sc * W.accel);
  }
}

void ReorientAction::calcDiff(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x,
                              const Eigen::Ref<const Vector>& u) {
  if (terminal_) {
    calcDiff(data, x);
    return;
  }
  const Vector uu = u;
  cost_derivatives(data, x, &uu);
  const Eigen::Index m = static_cast<Eigen::Index>(m_);
  const double h = h_;
  const auto phi = x.head<3>();
  Vector theta_m, w_m;
  midpoint(x, u, theta_m, w_m);
  Vector3 omega;
  Eigen::Matrix<double, 3, Eigen::Dynamic> W_theta(3, m), W_w(3, m);
  s_->kin->omega_derivatives(theta_m, w_m, omega, W_theta, W_w);
  const Vector3 Omega = h * omega;
  const Matrix3 D = pinocchio::exp3(Omega);
  const Matrix3 R_next = pinocchio::exp3(phi) * D;
  Matrix3 Jl, JeO, Jep;
  pinocchio::Jlog3(R_next, Jl);
  pinocchio::Jexp3(Omega, JeO);
  pinocchio::Jexp3(Vector3(phi), Jep);
  const Matrix3 JO = Jl * JeO;
  auto& Fx = data->Fx;
  auto& Fu = data->Fu;
  Fx.setZero();
  Fu.setZero();
  Fx.topLeftCorner<3, 3>() = Jl * D.transpose() * Jep;
  Fx.block(0, 3, 3, m) = h * JO * W_theta;
  Fx.block(0, 3 + m, 3, m) = h * JO * (W_theta * (h / 2) + W_w);
  Fu.topRows<3>() = h * JO * (W_theta * (h * h / 8) + W_w * (h / 2));
  for (Eigen::Index i = 0; i < m; ++i) {
    Fx(3 + i, 3 + i) = 1.0;
    Fx(3 + i, 3 + m + i) = h;
    Fx(3 + m + i, 3 + m + i) = 1.0;
    Fu(3 + i, i) = h * h / 2;
    Fu(3 + m + i, i) = h;
  }
}

void ReorientAction::calcDiff(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x) {
  cost_derivatives(data, x, nullptr);
}

}  // namespace orbit::planner
