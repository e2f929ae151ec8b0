// SelfCollisionConstraint (mirrors self_collision.py): velocity dampers between capsule pairs (Hoffman et al.
// 2024, eq. 5). For a pair at distance d, witness points p1, p2, normal n from p1 to p2:
//   n^T (J_p1 - J_p2) v <= max(min(xi (d - d_s) / dt, u_brake(d - d_s)), -recovery_speed),
// u_brake at the deceleration decel = brake_fraction sum_i |g_i| a_max,i the joints can give the row g; h_max =
// max(0, (d - d_s) / dt). Rows only for pairs closer than d_activation now or within horizon_s at their approach
// speed since d_prev. Distances and witness points: coal, through Pinocchio's computeDistances (as Python).
// Rows: INEQUALITY G v <= h, relaxed under SELF_COLLISION_RATE up to h_max.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "app/control/kinematics.hpp"  // first: Pinocchio's fwd.hpp

#include <coal/shape/geometric_shapes.h>
#include <pinocchio/algorithm/geometry.hpp>
#include <pinocchio/collision/distance.hpp>
#include <pinocchio/multibody/geometry.hpp>

#include "app/control/constraints/braking.hpp"
#include "app/control/constraints/constraint_rows.hpp"
#include "app/model/capsules.hpp"

namespace orbit {

// The damper rows, and what was measured on the way (mirrors self_collision.py's CollisionRows).
struct CollisionRows {
  Matrix G;                 // K x nv
  Vector h, h_max;          // K
  std::vector<int> active;  // listed pair index of each row
  double min_distance = std::numeric_limits<double>::infinity();
  int min_pair = -1;
  Vector d_all;  // every listed pair's distance
};

class SelfCollisionConstraint {
 public:
  SelfCollisionConstraint(const model::CapsuleSet& caps, double d_s, double d_activation, double xi,
                          const Vector& a_max, double dt, double brake_fraction, double horizon_s = 0.2,
                          double recovery_speed = 0.01)
      : d_s(d_s), d_activation(d_activation), xi(xi), a_max(a_max), brake_fraction(brake_fraction),
        horizon_s(horizon_s), recovery_speed(recovery_speed), dt(dt), geometry_model_(caps.geometry_model()),
        geometry_data_(std::make_unique<pinocchio::GeometryData>(geometry_model_)) {
    for (const auto& [i, j] : caps.pairs) {
      joint_1_.push_back(static_cast<int>(caps.joint[i]));
      joint_2_.push_back(static_cast<int>(caps.joint[j]));
    }
  }

  size_t n_pairs() const { return joint_1_.size(); }

  // Rows at this step into `out` (d_prev: the previous step's distances of every listed pair, or null).
  ConstraintRows rows(KinematicState& state, const Vector* d_prev, CollisionRows& out) {
    const int nv = state.model.nv;
    const auto P = static_cast<Eigen::Index>(n_pairs());
    out.active.clear();
    out.d_all.resize(P);
    if (P == 0) {
      out.G.resize(0, nv);
      out.h.resize(0);
      out.h_max.resize(0);
      out.min_distance = std::numeric_limits<double>::infinity();
      out.min_pair = -1;
      return view(out);
    }
    pinocchio::updateGeometryPlacements(state.model, state.data, geometry_model_, *geometry_data_);
    pinocchio::computeDistances(geometry_model_, *geometry_data_);
    const auto& results = geometry_data_->distanceResults;
    Eigen::Index k_min = 0;
    for (Eigen::Index p = 0; p < P; ++p) {
      out.d_all[p] = results[p].min_distance;
      if (out.d_all[p] < out.d_all[k_min]) k_min = p;
    }
    out.min_distance = out.d_all[k_min];
    out.min_pair = static_cast<int>(k_min);
    for (Eigen::Index p = 0; p < P; ++p) {
      double d_pred = out.d_all[p];
      if (d_prev != nullptr) d_pred = out.d_all[p] - std::max(((*d_prev)[p] - out.d_all[p]) / dt, 0.0) * horizon_s;
      if (d_pred < d_activation) out.active.push_back(static_cast<int>(p));
    }
    const auto K = static_cast<Eigen::Index>(out.active.size());
    points_.resize(2 * K, 3);
    normals_.resize(2 * K, 3);
    joints_.resize(2 * K);
    for (Eigen::Index r = 0; r < K; ++r) {
      const int p = out.active[r];
      const auto& res = results[p];
      points_.row(r) = res.nearest_points[0].transpose();
      points_.row(K + r) = res.nearest_points[1].transpose();
      normals_.row(r) = res.normal.transpose();
      normals_.row(K + r) = res.normal.transpose();
      joints_[r] = joint_1_[p];
      joints_[K + r] = joint_2_[p];
    }
    state.point_jacobian_along(joints_, points_, normals_, J_);
    out.G = J_.topRows(K) - J_.bottomRows(K);
    out.h.resize(K);
    out.h_max.resize(K);
    for (Eigen::Index r = 0; r < K; ++r) {
      const double decel = brake_fraction * out.G.row(r).tail(nv - 6).cwiseAbs().dot(a_max) + 1e-9;
      const double margin = out.d_all[out.active[r]] - d_s;
      const double bound = std::min(xi * margin / dt, braking_speed(margin, decel, dt));
      out.h[r] = std::max(bound, -recovery_speed);
      out.h_max[r] = std::max(margin / dt, 0.0);
    }
    return view(out);
  }

  double d_s, d_activation, xi;
  Vector a_max;
  double brake_fraction, horizon_s, recovery_speed, dt;

 private:
  static ConstraintRows view(const CollisionRows& c) {
    ConstraintRows r;
    r.kind = INEQUALITY;
    r.G = &c.G;
    r.h = &c.h;
    r.h_max = &c.h_max;
    r.relaxation = SELF_COLLISION_RATE;
    return r;
  }

  pinocchio::GeometryModel geometry_model_;
  std::unique_ptr<pinocchio::GeometryData> geometry_data_;
  std::vector<int> joint_1_, joint_2_;  // per listed pair, the joint of each side
  RowMatrix points_, normals_;
  std::vector<int> joints_;
  Matrix J_;
};

}  // namespace orbit
