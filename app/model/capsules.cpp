#include "app/model/capsules.hpp"

#include <stdexcept>
#include <string>

namespace orbit::model {

void CapsuleSet::check(const pinocchio::Model& model) const {
  const std::size_t n = size();
  if (joint.size() != n || frame.size() != n || jMc.size() != n || length.size() != n)
    throw std::invalid_argument("capsules: one parent joint, frame, placement, radius and length each");
  for (std::size_t k = 0; k < n; ++k)
    if (joint[k] >= static_cast<pinocchio::JointIndex>(model.njoints) ||
        frame[k] >= static_cast<pinocchio::FrameIndex>(model.nframes))
      throw std::invalid_argument("capsules: capsule " + std::to_string(k) + " beyond the model's joints or frames");
  for (const auto& [i, j] : pairs)
    if (i < 0 || j < 0 || static_cast<std::size_t>(i) >= n || static_cast<std::size_t>(j) >= n)
      throw std::invalid_argument("pairs: capsule index out of range");
}

std::shared_ptr<coal::Capsule> CapsuleSet::shape(std::size_t k) const {
  return std::make_shared<coal::Capsule>(radius[k], length[k]);
}

pinocchio::GeometryModel CapsuleSet::geometry_model() const {
  pinocchio::GeometryModel gm;
  for (std::size_t k = 0; k < size(); ++k)
    gm.addGeometryObject(pinocchio::GeometryObject("capsule_" + std::to_string(k), joint[k], frame[k], jMc[k],
                                                   shape(k)));
  for (const auto& [i, j] : pairs) gm.addCollisionPair(pinocchio::CollisionPair(i, j));
  return gm;
}

}  // namespace orbit::model
