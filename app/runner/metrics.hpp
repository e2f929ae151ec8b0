// RunBookkeeping (mirrors metrics.py's RunBookkeeping): the runner's per-step figures, bound as
// app.runner._metrics_core (_metrics_core.cpp).
#pragma once

#include <cmath>
#include <memory>
#include <vector>

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <Eigen/Core>
#include <coal/distance.h>
#include <coal/shape/geometric_shapes.h>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include "app/model/capsules.hpp"

namespace orbit::runner {

using Vector = Eigen::VectorXd;

/// Over a run: the net turn `sum log3(R_k^T R_k+1)`, the CoM drift `max |c(q_k) - c(q_0)|` and the smallest
/// signed surface distance over the capsules' listed pairs, every one read at the configurations a run passes
/// through.
class RunBookkeeping {
 public:
  RunBookkeeping(const pinocchio::Model& model, model::CapsuleSet capsules);

  /// Starts a run at `q0`: no turn, no drift, the pairs' distance at `q0`.
  void reset(const Eigen::Ref<const Vector>& q0);

  /// After one step `q -> q_next`.
  void step(const Eigen::Ref<const Vector>& q, const Eigen::Ref<const Vector>& q_next);

  /// The smallest signed distance over the pairs at `q` (forward kinematics first).
  double min_distance(const Eigen::Ref<const Vector>& q);

  const Eigen::Vector3d& turn() const { return turn_; }
  double com_drift() const { return com_drift_; }
  double min_all_pairs() const { return min_all_pairs_; }
  std::size_t n_pairs() const { return capsules_.pairs.size(); }
  std::size_t nq() const { return static_cast<std::size_t>(model_.nq); }

 private:
  /// The smallest distance over the pairs from `data_.oMi`.
  double min_distance_placed();

  pinocchio::Model model_;
  pinocchio::Data data_;
  model::CapsuleSet capsules_;
  std::vector<std::shared_ptr<coal::Capsule>> shapes_;
  std::vector<coal::ComputeDistance> distance_;  // one per pair: the shape-pair dispatch done once
  std::vector<coal::Transform3s> oMc_;
  coal::DistanceRequest request_;
  coal::DistanceResult result_;
  Eigen::Vector3d com0_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d turn_ = Eigen::Vector3d::Zero();
  double com_drift_ = 0.0;
  double min_all_pairs_ = INFINITY;
};

}  // namespace orbit::runner
