// KinematicSimulation: see kinematic.hpp (and kinematic.py, the reference).
#include "app/sim/kinematic.hpp"

#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <Eigen/LU>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/centroidal.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

namespace orbit::sim {

KinematicSimulation::KinematicSimulation(const pinocchio::Model& model, int max_iterations, double tol)
    : model_(model),
      data_(model_),
      max_iterations_(max_iterations),
      tol_(tol),
      delta_(model_.nv),
      q_mid_(model_.nq),
      diff_(model_.nv) {
  if (model_.nv < 6) throw std::invalid_argument("KinematicSimulation: the model has no free-flyer base");
}

void KinematicSimulation::base_from_momentum(const Eigen::Ref<const Vector>& q_mid) {
  const auto& Ag = pinocchio::computeCentroidalMap(model_, data_, q_mid);
  Ab_ = Ag.leftCols<6>();
  base_.noalias() = Ag.rightCols(model_.nv - 6) * delta_.tail(model_.nv - 6);
  base_ = -Ab_.partialPivLu().solve(base_);
}

int KinematicSimulation::step(const Eigen::Ref<const Vector>& q, const Eigen::Ref<const Vector>& v, double dt,
                           Eigen::Ref<Vector> q_next, Eigen::Ref<Vector> v_real) {
  delta_ = v * dt;
  double change = INFINITY;
  int it = 0;
  while (it < max_iterations_) {
    ++it;
    pinocchio::integrate(model_, q, delta_, q_next);
    pinocchio::interpolate(model_, q, q_next, 0.5, q_mid_);
    base_from_momentum(q_mid_);
    change = (base_ - delta_.head<6>()).cwiseAbs().maxCoeff();
    delta_.head<6>() = base_;
    if (change <= tol_) break;
  }
  if (change > tol_ && change > 1e-9) {
    char msg[120];
    std::snprintf(msg, sizeof msg, "momentum-conserving base step did not converge (last change %.1e)", change);
    throw std::runtime_error(msg);
  }
  pinocchio::integrate(model_, q, delta_, q_next);
  v_real = delta_ / dt;
  return it;
}

void KinematicSimulation::integrated_momentum(const Eigen::Ref<const Vector>& q, const Eigen::Ref<const Vector>& q_next,
                                           double dt, Eigen::Ref<Vector6> h) {
  pinocchio::interpolate(model_, q, q_next, 0.5, q_mid_);
  const auto& Ag = pinocchio::computeCentroidalMap(model_, data_, q_mid_);
  pinocchio::difference(model_, q, q_next, diff_);
  h.noalias() = Ag * diff_;
  h /= dt;
}

Eigen::Vector3d KinematicSimulation::com(const Eigen::Ref<const Vector>& q) {
  return pinocchio::centerOfMass(model_, data_, q);
}

}  // namespace orbit::sim
