// KinematicState (mirrors kinematics.py): the Pinocchio quantities the tasks and constraints read at one q.
//   Ag = computeCentroidalMap(q) (6 x nv; h = Ag v about the CoM, world-aligned axes, LOCAL base velocity);
//   J_world = data.J (WORLD joint Jacobians, filled by the same call); R_base = oMi[1].rotation;
//   camera oMc and its LOCAL Jacobian J_cam, on first use after update (only visual servoing reads them);
//   a point p fixed to joint j's body moving along n: n^T J_p = [n; p x n]^T J_world, masked to j's support.
#pragma once

#include <vector>

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <Eigen/Dense>
#include <pinocchio/algorithm/centroidal.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

namespace orbit {

using Vector = Eigen::VectorXd;
using Matrix = Eigen::MatrixXd;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct KinematicState {
  const pinocchio::Model& model;
  pinocchio::Data data;
  Vector q;
  Matrix Ag;
  Eigen::Matrix3d R_base = Eigen::Matrix3d::Identity();
  Matrix joint_support;  // njoints x nv: 1 where a column moves joint j
  pinocchio::FrameIndex camera_frame_id;

  KinematicState(const pinocchio::Model& m, pinocchio::FrameIndex camera)
      : model(m), data(m), q(m.nq), Ag(6, m.nv), joint_support(Matrix::Zero(m.njoints, m.nv)),
        camera_frame_id(camera), J_cam_(Matrix::Zero(6, m.nv)) {
    for (int j = 1; j < m.njoints; ++j)
      for (auto k : m.supports[j])
        if (k > 0) joint_support.row(j).segment(m.idx_vs[k], m.nvs[k]).setOnes();
  }

  void update(const Eigen::Ref<const Vector>& q_in) {
    q = q_in;
    pinocchio::computeCentroidalMap(model, data, q);
    Ag = data.Ag;
    R_base = data.oMi[1].rotation();
    camera_valid_ = false;
  }

  const Matrix& J_cam() {
    camera();
    return J_cam_;
  }
  const pinocchio::SE3& oMc() {
    camera();
    return oMc_;
  }

  // Rows n_k^T J_{p_k} (K x nv) of points p_k (K x 3) on the bodies of joints joint_ids[k], along n_k.
  void point_jacobian_along(const std::vector<int>& joint_ids, const RowMatrix& points, const RowMatrix& normals,
                            Matrix& out) const {
    const auto K = static_cast<Eigen::Index>(joint_ids.size());
    out.resize(K, model.nv);
    Eigen::Matrix<double, 1, 6> w;
    for (Eigen::Index k = 0; k < K; ++k) {
      const Eigen::Vector3d p = points.row(k).transpose(), n = normals.row(k).transpose();
      w.head<3>() = n.transpose();
      w.tail<3>() = p.cross(n).transpose();
      out.row(k) = (w * data.J).cwiseProduct(joint_support.row(joint_ids[k]));
    }
  }

 private:
  void camera() {
    if (camera_valid_) return;
    pinocchio::updateFramePlacement(model, data, camera_frame_id);
    J_cam_.setZero();
    pinocchio::getFrameJacobian(model, data, camera_frame_id, pinocchio::LOCAL, J_cam_);
    oMc_ = data.oMf[camera_frame_id];
    camera_valid_ = true;
  }

  bool camera_valid_ = false;
  Matrix J_cam_;
  pinocchio::SE3 oMc_;
};

}  // namespace orbit
