#include "app/planner/image_goal.hpp"  // first: Pinocchio's fwd.hpp sets Boost.MPL's limits

#include <algorithm>
#include <array>
#include <cmath>
#include <tuple>
#include <vector>

#include <pinocchio/spatial/explog.hpp>
#include <pinocchio/spatial/skew.hpp>

namespace orbit::planner {

namespace {

constexpr double kMinDepth = 0.05, kBarrier = 10.0, kSameCost = 1e-9;
constexpr int kRough = 8, kFine = 100, kKept = 3;

// image_goal.py's CUBE, in its order: permutations of (0, 1, 2) in lexicographic order, signs (+, -) per axis in
// itertools.product's order, the proper ones.
std::vector<Eigen::Matrix3d> cube() {
  std::vector<Eigen::Matrix3d> out;
  std::array<int, 3> perm{0, 1, 2};
  do {
    for (int s = 0; s < 8; ++s) {
      Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
      for (int i = 0; i < 3; ++i) M(i, perm[static_cast<std::size_t>(i)]) = (s >> (2 - i)) & 1 ? -1.0 : 1.0;
      if (M.determinant() > 0) out.push_back(M);
    }
  } while (std::next_permutation(perm.begin(), perm.end()));
  return out;
}

struct Problem {
  Eigen::Vector3d com, r;
  Eigen::Matrix3d bRc;
  const Eigen::MatrixXd& points;
  const Eigen::MatrixXd& s_d;

  // image_goal.py's residual: features (2N), then depth barriers (N), and the Jacobian in delta (R exp3(delta)).
  void residual(const Eigen::Matrix3d& R, Eigen::VectorXd& res, Eigen::MatrixXd& J) const {
    const Eigen::Index N = points.rows();
    const Eigen::Matrix3d Rc = R * bRc;
    const Eigen::Vector3d p_c = com + R * r;
    const Eigen::Matrix3d A = bRc.transpose() * pinocchio::skew(r);
    res.setZero(3 * N);
    J.setZero(3 * N, 3);
    for (Eigen::Index k = 0; k < N; ++k) {
      const Eigen::Vector3d X = Rc.transpose() * (points.row(k).transpose() - p_c);
      const double Z = X[2], Zf = std::max(Z, kMinDepth);
      const Eigen::Matrix3d dX = A + pinocchio::skew(X) * bRc.transpose();
      res[2 * k] = X[0] / Zf - s_d(k, 0);
      res[2 * k + 1] = X[1] / Zf - s_d(k, 1);
      if (Z > kMinDepth) {
        J.row(2 * k) = (dX.row(0) - X[0] / Z * dX.row(2)) / Z;
        J.row(2 * k + 1) = (dX.row(1) - X[1] / Z * dX.row(2)) / Z;
      } else {
        J.row(2 * k) = dX.row(0) / kMinDepth;
        J.row(2 * k + 1) = dX.row(1) / kMinDepth;
        res[2 * N + k] = kBarrier * (kMinDepth - Z);
        J.row(2 * N + k) = -kBarrier * dX.row(2);
      }
    }
  }

  // image_goal.py's fit: the attitude reached from R and its cost 1/2 |res|^2.
  std::pair<Eigen::Matrix3d, double> fit(Eigen::Matrix3d R, int iterations) const {
    Eigen::VectorXd res, res_new;
    Eigen::MatrixXd J, J_new;
    residual(R, res, J);
    double cost = 0.5 * res.squaredNorm(), mu = 1e-3;
    for (int i = 0; i < iterations; ++i) {
      const Eigen::Matrix3d H = J.transpose() * J + mu * Eigen::Matrix3d::Identity();
      const Eigen::Vector3d delta = -H.partialPivLu().solve(J.transpose() * res);
      if (delta.norm() < 1e-12) break;
      const Eigen::Matrix3d R_new = R * pinocchio::exp3(delta);
      residual(R_new, res_new, J_new);
      const double cost_new = 0.5 * res_new.squaredNorm();
      if (cost_new < cost) {
        R = R_new;
        std::swap(res, res_new);
        std::swap(J, J_new);
        cost = cost_new;
        mu = std::max(mu / 3.0, 1e-12);
      } else {
        mu *= 4.0;
        if (mu > 1e8) break;
      }
    }
    return {R, cost};
  }
};

}  // namespace

ImageGoalResult image_goal(const Eigen::Matrix3d& R_now, const Eigen::Vector3d& com, const Eigen::Vector3d& r,
                           const Eigen::Matrix3d& bRc, const Eigen::MatrixXd& points, const Eigen::MatrixXd& s_d) {
  const Problem p{com, r, bRc, points, s_d};
  const auto turn = [&](const Eigen::Matrix3d& R) {
    return pinocchio::log3(Eigen::Matrix3d(R_now.transpose() * R)).norm();
  };
  static const std::vector<Eigen::Matrix3d> starts = cube();
  std::vector<std::tuple<double, double, Eigen::Matrix3d>> rough;
  for (const auto& C : starts) {
    const auto [R, cost] = p.fit(R_now * C, kRough);
    rough.emplace_back(cost, turn(R), R);
  }
  std::stable_sort(rough.begin(), rough.end(), [](const auto& a, const auto& b) {
    return std::tie(std::get<0>(a), std::get<1>(a)) < std::tie(std::get<0>(b), std::get<1>(b));
  });
  ImageGoalResult best{Eigen::Matrix3d::Identity(), INFINITY, INFINITY};
  double best_cost = INFINITY;
  for (int i = 0; i < kKept && i < static_cast<int>(rough.size()); ++i) {
    const auto [R, cost] = p.fit(std::get<2>(rough[static_cast<std::size_t>(i)]), kFine);
    const double t = turn(R);
    if (i == 0 || cost < best_cost - kSameCost || (std::abs(cost - best_cost) <= kSameCost && t < best.turn)) {
      best = {R, 0.0, t};
      best_cost = cost;
    }
  }
  best.residual = std::sqrt(2.0 * best_cost);
  return best;
}

}  // namespace orbit::planner
