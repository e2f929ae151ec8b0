// KinematicSimulation (mirrors kinematic.py's KinematicSimulation): the kinematic simulation's momentum-conserving
// base solve, bound as app.sim._sim_core (_sim_core.cpp).
#pragma once

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <Eigen/Core>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

namespace orbit::sim {

using Vector = Eigen::VectorXd;
using Vector6 = Eigen::Matrix<double, 6, 1>;

/// The joints move by the commanded joint velocities; the base displacement solves
/// `A(q_mid) difference(q, q_next) = 0`, `q_mid = interpolate(q, q_next, 1/2)`, by iterating the midpoint
/// (a fixed point): the midpoint rule, second-order accurate, momentum exact at the midpoint.
class KinematicSimulation {
 public:
  KinematicSimulation(const pinocchio::Model& model, int max_iterations = 30, double tol = 1e-14);

  /// `q_next` and the velocity realised, `difference(q, q_next) / dt`; returns the iterations taken.
  /// Throws std::runtime_error when the fixed point has not converged to 1e-9.
  int step(const Eigen::Ref<const Vector>& q, const Eigen::Ref<const Vector>& v, double dt,
           Eigen::Ref<Vector> q_next, Eigen::Ref<Vector> v_real);

  /// `A(q_mid) difference(q, q_next) / dt`: the momentum [linear; angular] the integrated step carries.
  void integrated_momentum(const Eigen::Ref<const Vector>& q, const Eigen::Ref<const Vector>& q_next, double dt,
                           Eigen::Ref<Vector6> h);

  /// Centre of mass at `q` (world).
  Eigen::Vector3d com(const Eigen::Ref<const Vector>& q);

  const pinocchio::Model& model() const { return model_; }

 private:
  /// `v_b = -A_b^-1 A_j delta_j`: the base displacement that makes `Ag [v_b; delta_j] = 0` at `q_mid`.
  void base_from_momentum(const Eigen::Ref<const Vector>& q_mid);

  pinocchio::Model model_;
  pinocchio::Data data_;
  int max_iterations_;
  double tol_;
  Vector delta_, q_mid_, diff_;
  Vector6 base_;
  Eigen::Matrix<double, 6, 6> Ab_;
};

}  // namespace orbit::sim
