#include "cpp/sim/osc.h"

#include <algorithm>
#include <cmath>

namespace hiroc::sim {
namespace {

// Inverse of a symmetric positive semi-definite matrix, pseudo-inverse near a singularity
// (np.linalg.pinv's role in osc.py).
template <int N>
Eigen::Matrix<double, N, N> SymmetricPinv(const Eigen::Matrix<double, N, N>& a) {
  using Mat = Eigen::Matrix<double, N, N>;
  Eigen::LDLT<Mat> ldlt(a);
  const auto d = ldlt.vectorD();
  if (ldlt.info() == Eigen::Success && d.minCoeff() > 1e-9 * std::max(1.0, d.maxCoeff())) {
    return ldlt.solve(Mat::Identity());
  }
  Eigen::JacobiSVD<Mat> svd(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const auto& s = svd.singularValues();
  Eigen::Matrix<double, N, 1> inv;
  for (int i = 0; i < N; ++i) inv[i] = s[i] > 1e-12 * std::max(1.0, s[0]) ? 1.0 / s[i] : 0.0;
  return svd.matrixV() * inv.asDiagonal() * svd.matrixU().transpose();
}

}  // namespace

Eigen::Vector3d OrientationError(const Eigen::Matrix3d& desired, const Eigen::Matrix3d& current) {
  Eigen::Vector3d e = Eigen::Vector3d::Zero();
  for (int i = 0; i < 3; ++i) e += current.col(i).cross(desired.col(i));
  return 0.5 * e;
}

void OscController::Reset(const PandaKinematics& kin, const Vector7d& q) {
  goal_pos_ = kin.grip.translation();
  goal_ori_ = kin.grip.linear();
  posture_ = q;
}

void OscController::SetGoalState(const Eigen::Vector3d& pos, const Eigen::Matrix3d& ori,
                                 const Vector7d& posture) {
  goal_pos_ = pos;
  goal_ori_ = ori;
  posture_ = posture;
}

void OscController::SetGoal(const PandaKinematics& kin, const double delta[6]) {
  Eigen::Vector3d dp, dr;
  for (int i = 0; i < 3; ++i) {
    dp[i] = std::clamp(delta[i], -1.0, 1.0) * config_.max_delta_pos;
    dr[i] = std::clamp(delta[i + 3], -1.0, 1.0) * config_.max_delta_rot;
  }
  goal_pos_ = kin.grip.translation() + dp;
  // robosuite 1.4 keeps the previous orientation goal when the rotation is exactly zero; below
  // 1e-12 rad the axis is not computable (the norm underflows), and the goal is the current one
  if (dr[0] != 0 || dr[1] != 0 || dr[2] != 0) {
    const double angle = dr.norm();
    goal_ori_ = angle > 1e-12
                    ? Eigen::Matrix3d(Eigen::AngleAxisd(angle, dr / angle).toRotationMatrix() *
                                      kin.grip.linear())
                    : kin.grip.linear();
  }
}

Vector7d OscController::Torques(const PandaModel& model, const PandaKinematics& kin,
                                const Vector7d& q, const Vector7d& qd,
                                const Eigen::Vector3d& gravity) const {
  const Jacobian j = GripJacobian(kin);
  const Matrix7d mass = MassMatrix(model, kin);
  const Matrix7d mass_inv = mass.llt().solve(Matrix7d::Identity());
  const Eigen::Matrix<double, 6, 6> lambda_inv = j * mass_inv * j.transpose();
  const Eigen::Matrix<double, 6, 6> lambda = SymmetricPinv<6>(lambda_inv);
  const Eigen::Matrix3d lambda_pos = SymmetricPinv<3>(lambda_inv.topLeftCorner<3, 3>());
  const Eigen::Matrix3d lambda_ori = SymmetricPinv<3>(lambda_inv.bottomRightCorner<3, 3>());

  const double kd = 2 * std::sqrt(config_.kp) * config_.damping_ratio;
  const Eigen::Matrix<double, 6, 1> vel = j * qd;
  const Eigen::Vector3d force =
      config_.kp * (goal_pos_ - kin.grip.translation()) - kd * vel.head<3>();
  const Eigen::Vector3d moment =
      config_.kp * OrientationError(goal_ori_, kin.grip.linear()) - kd * vel.tail<3>();
  Eigen::Matrix<double, 6, 1> wrench;
  wrench << lambda_pos * force, lambda_ori * moment;

  // null space: J̄ = M⁻¹ Jᵀ Λ, N = I − J̄ J; posture torque M (kp (q0 − q) − kd q̇)
  const Eigen::Matrix<double, kArmDof, 6> j_bar = mass_inv * j.transpose() * lambda;
  const Matrix7d null = Matrix7d::Identity() - j_bar * j;
  const double null_kd = 2 * std::sqrt(config_.null_kp);
  const Vector7d posture = mass * (config_.null_kp * (posture_ - q) - null_kd * qd);

  Vector7d tau = j.transpose() * wrench + BiasForces(model, kin, qd, gravity) +
                 null.transpose() * posture;
  return tau.cwiseMax(-model.torque_limit).cwiseMin(model.torque_limit);
}

}  // namespace hiroc::sim
