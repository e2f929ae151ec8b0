// The planner's reduced model in C++ (mirrors kinematics.py and model.py, the readable references, held equal by
// tests/test_planner_core.py): the base's turn from the planned joints by A(q) v = 0, capsule distances with their
// Jacobians, and one knot of the optimal control problem as a Crocoddyl action model.
//
// State x = [phi (3), theta (m), w (m)]: the base attitude R = R_ref exp3(phi), the planned joints and their
// velocities; control u = the joints' accelerations (BoxFDDP holds |u| <= a_limit). One knot of length h:
//   theta_m = theta + w h/2 + u h^2/8, w_m = w + u h/2, Omega = h omega(theta_m, w_m),
//   phi+ = log3(exp3(phi) exp3(Omega)), theta+ = theta + w h + u h^2/2, w+ = w + u h.
// Cost (running: times h; Gauss-Newton Hessians): 1/2 sum weight r^2 over the attitude error in the chart, phi -
// phi_goal (R_ref halfway along the turn: smooth along all of it, a 180 deg turn too), the
// accelerations, velocities, posture (to theta_d), and penalties zero inside the limits: joint ranges, v_limit and
// every capsule pair closer than d_min. The posture weights are raised by `posture_goal` (running knots) and
// `posture_terminal` for a goal that asks for the posture too (an image target's attitude holds only at q_d:
// image_goal.py).
#pragma once

#include <memory>
#include <vector>

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <Eigen/Dense>
#include <crocoddyl/core/action-base.hpp>
#include <crocoddyl/core/states/euclidean.hpp>
#include <pinocchio/container/aligned-vector.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include "app/model/capsules.hpp"

namespace orbit::planner {

using Vector = Eigen::VectorXd;
using Matrix = Eigen::MatrixXd;
using Matrix3 = Eigen::Matrix3d;
using Vector3 = Eigen::Vector3d;

// ReducedKinematics (kinematics.py): the planned joints' configuration theta, with the base at the identity and the
// other joints held; the base's angular velocity (LOCAL) and the capsule distances, with their Jacobians.
class ReducedKinematics {
 public:
  ReducedKinematics(pinocchio::Model model, model::CapsuleSet capsules, std::vector<int> planned,
                    const Vector& q_joints);

  void set_held(const Eigen::Ref<const Vector>& q_joints);
  Vector3 omega(const Eigen::Ref<const Vector>& theta, const Eigen::Ref<const Vector>& w);
  // omega, d omega / d theta (3 x m) and d omega / d w (3 x m).
  void omega_derivatives(const Eigen::Ref<const Vector>& theta, const Eigen::Ref<const Vector>& w, Vector3& omega,
                         Eigen::Matrix<double, 3, Eigen::Dynamic>& d_theta, Eigen::Matrix<double, 3, Eigen::Dynamic>& d_w);
  // Distances of every pair (P) at theta.
  const Vector& distances(const Eigen::Ref<const Vector>& theta);
  // Distances (P) and the Jacobian rows (P x m) of the pairs closer than `below` (the others' rows are zero).
  void distance_derivatives(const Eigen::Ref<const Vector>& theta, double below, Vector& d, Matrix& J);

  std::size_t m() const { return planned_.size(); }
  std::size_t pairs() const { return capsules_.pairs.size(); }

 private:
  void configure(const Eigen::Ref<const Vector>& theta);
  // End points and closest points of every pair at data_.oMi: fills d_, and the witness points and normals.
  void pair_distances();

  pinocchio::Model model_;
  pinocchio::Data data_;
  model::CapsuleSet capsules_;
  std::vector<int> planned_;
  Vector q_, v_;
  std::vector<pinocchio::JointIndex> planned_joint_;  // the joint of each planned column
  PINOCCHIO_ALIGNED_STD_VECTOR(pinocchio::Motion) ov_;  // world twist of each body
  PINOCCHIO_ALIGNED_STD_VECTOR(pinocchio::Force) h_sub_;  // momentum of each subtree about the world origin
  Matrix support_;  // njoints x m: 1 where a planned column moves joint j
  std::vector<Vector3> a_, b_;                                // capsule end points (world)
  Vector d_;
  std::vector<Vector3> p_i_, p_j_, n_;
};

struct Weights {
  double attitude, attitude_terminal, accel, velocity, velocity_terminal, posture, limits, speed, collision;
};

struct Bounds {
  Vector q_lower, q_upper, v_limit, a_limit, theta_d;
  double d_min;
};

// What every knot of one problem shares: the kinematics, the limits, the weights and the goal in the chart
// (R_goal = R_ref exp3(phi_goal)).
struct Shared {
  std::shared_ptr<ReducedKinematics> kin;
  Bounds bounds;
  Weights weights;
  Vector3 phi_goal = Vector3::Zero();
  double posture_goal = 0.0, posture_terminal = 0.0;
};

// ReorientAction (model.py): a running knot of length h, or the terminal one (no motion, its own weights, unscaled).
class ReorientAction : public crocoddyl::ActionModelAbstractTpl<double> {
 public:
  using Base = crocoddyl::ActionModelAbstractTpl<double>;
  using Data = crocoddyl::ActionDataAbstractTpl<double>;

  ReorientAction(std::shared_ptr<Shared> shared, double h, bool terminal);

  void calc(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x,
            const Eigen::Ref<const Vector>& u) override;
  void calc(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x) override;
  void calcDiff(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x,
                const Eigen::Ref<const Vector>& u) override;
  void calcDiff(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x) override;

  std::shared_ptr<crocoddyl::ActionModelBase> cloneAsDouble() const override;
  std::shared_ptr<crocoddyl::ActionModelBase> cloneAsFloat() const override;
#ifdef CROCODDYL_WITH_CODEGEN
  std::shared_ptr<crocoddyl::ActionModelBase> cloneAsADDouble() const override;
#endif

  // The next state (running knots; the terminal one stays).
  void step(const Eigen::Ref<const Vector>& x, const Eigen::Ref<const Vector>& u, Eigen::Ref<Vector> x_next) const;

 private:
  double cost(const Eigen::Ref<const Vector>& x, const Vector* u) const;
  // The knot's midpoint, where the base's turn is evaluated: theta_m, w_m.
  void midpoint(const Eigen::Ref<const Vector>& x, const Eigen::Ref<const Vector>& u, Vector& theta_m,
                Vector& w_m) const;
  void cost_derivatives(const std::shared_ptr<Data>& data, const Eigen::Ref<const Vector>& x, const Vector* u) const;

  std::shared_ptr<Shared> s_;
  double h_, scale_;
  bool terminal_;
  std::size_t m_;
};

}  // namespace orbit::planner
