// CapsuleSet (mirrors capsules.py's CapsuleSet): the robot's capsules and the listed pairs, as capsule_arrays in
// capsules.py marshals them for every compiled module. Each capsule is a coal capsule about its local z axis (the
// full segment length `length`, coal's lz), placed by jMc in the frame of its parent joint.
#pragma once

#include <cstddef>
#include <memory>
#include <utility>
#include <vector>

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <coal/shape/geometric_shapes.h>
#include <pinocchio/multibody/geometry.hpp>
#include <pinocchio/multibody/model.hpp>

namespace orbit::model {

struct CapsuleSet {
  std::vector<pinocchio::JointIndex> joint;  // parent joint of each capsule (CapsuleSet.joint_ids)
  std::vector<pinocchio::FrameIndex> frame;  // the link frame it is given in (CapsuleSet.frame_ids)
  std::vector<pinocchio::SE3> jMc;           // coal's capsule frame (z along the segment, centred), joint frame
  std::vector<double> radius, length;
  std::vector<std::pair<int, int>> pairs;  // the listed pairs, as capsule indices

  std::size_t size() const { return radius.size(); }
  // Throws std::invalid_argument unless every capsule has one joint, frame, placement, radius and length of
  // `model`'s, and every pair names two capsules.
  void check(const pinocchio::Model& model) const;
  std::shared_ptr<coal::Capsule> shape(std::size_t k) const;
  // As CapsuleSet.add_to: one coal capsule per capsule, and the listed pairs, in a new geometry model.
  pinocchio::GeometryModel geometry_model() const;
};

}  // namespace orbit::model
