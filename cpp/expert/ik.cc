#include "cpp/expert/ik.h"

#include <nlopt.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace hiroc::expert {
namespace {

using sim::kArmDof;
using sim::Vector7d;

struct Problem {
  const IkRequest* req;
  const sim::PandaModel* model;
};

// Points on the arm that must clear the floor: the elbow, wrist and flange origins and the
// grip site (the fingertips sit about 4 mm past it).
constexpr int kSampleLinks[] = {4, 5, 6, 7};

double Objective(unsigned n, const double* x, double* grad, void* data) {
  const Problem& p = *static_cast<Problem*>(data);
  const Eigen::Map<const Vector7d> q(x);
  sim::PandaKinematics kin;
  sim::ForwardKinematics(*p.model, p.req->base, q, &kin);
  const sim::Jacobian j = sim::GripJacobian(kin);
  const Eigen::Vector3d dp = kin.grip.translation() - p.req->target_pos;
  const Eigen::Matrix3d& r = kin.grip.linear();
  const Eigen::Matrix3d& rt = p.req->target_rot;
  double f = dp.squaredNorm() + p.req->rot_weight * (r - rt).squaredNorm() +
             p.req->seed_weight * (q - p.req->seed).squaredNorm();
  Vector7d g = 2 * j.topRows<3>().transpose() * dp + 2 * p.req->seed_weight * (q - p.req->seed);
  // d||R − R*||² / dq_i = −2 tr(R*ᵀ [ω_i]× R)
  for (int i = 0; i < kArmDof; ++i) {
    const Eigen::Vector3d w = j.block<3, 1>(3, i);
    Eigen::Matrix3d skew;
    skew << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
    g[i] += -2 * p.req->rot_weight * (rt.transpose() * skew * r).trace();
  }
  if (grad) std::copy(g.data(), g.data() + n, grad);
  return f;
}

// Constraint: floor_z + margin − z(point) <= 0 for each sample point.
void Clearance(unsigned m, double* result, unsigned n, const double* x, double* grad, void* data) {
  const Problem& p = *static_cast<Problem*>(data);
  const Eigen::Map<const Vector7d> q(x);
  sim::PandaKinematics kin;
  sim::ForwardKinematics(*p.model, p.req->base, q, &kin);
  for (unsigned k = 0; k < m; ++k) {
    const bool grip = k + 1 == m;
    const int link = grip ? kArmDof : kSampleLinks[k];
    const Eigen::Vector3d point = grip ? kin.grip.translation() : kin.link[link].translation();
    result[k] = p.req->floor_z + (grip ? p.req->tip_margin : p.req->margin) - point.z();
    if (grad) {
      const auto jp = sim::PointJacobian(kin, link, point);
      for (unsigned i = 0; i < n; ++i) grad[k * n + i] = -jp(2, i);
    }
  }
}

IkResult SolveOnce(const IkRequest& request, const Vector7d& start) {
  const sim::PandaModel& model = sim::PandaModel::Get();
  Problem problem{&request, &model};
  nlopt::opt opt(nlopt::LD_SLSQP, kArmDof);
  opt.set_lower_bounds(std::vector<double>(model.lower.data(), model.lower.data() + kArmDof));
  opt.set_upper_bounds(std::vector<double>(model.upper.data(), model.upper.data() + kArmDof));
  opt.set_min_objective(Objective, &problem);
  const unsigned num_points = std::size(kSampleLinks) + 1;
  opt.add_inequality_mconstraint(Clearance, &problem, std::vector<double>(num_points, 1e-4));
  opt.set_xtol_abs(1e-7);
  opt.set_ftol_abs(1e-12);
  opt.set_maxeval(request.max_evals);
  const Vector7d clamped = start.cwiseMax(model.lower).cwiseMin(model.upper);
  std::vector<double> x(clamped.data(), clamped.data() + kArmDof);
  double f = 0;
  try {
    opt.optimize(x, f);
  } catch (const std::exception&) {
    // SLSQP can stop on round-off near the optimum; x holds the best point so far
  }
  IkResult out;
  out.q = Eigen::Map<const Vector7d>(x.data());
  sim::PandaKinematics kin;
  sim::ForwardKinematics(model, request.base, out.q, &kin);
  out.pos_error = (kin.grip.translation() - request.target_pos).norm();
  out.rot_error = Eigen::AngleAxisd(kin.grip.linear() * request.target_rot.transpose()).angle();
  double lowest = 1e9;
  for (int link : kSampleLinks) lowest = std::min(lowest, kin.link[link].translation().z());
  out.clearance = lowest - request.floor_z;
  out.ok = out.pos_error < 0.01 && out.rot_error < 0.1 && out.clearance > request.margin - 1e-3 &&
           kin.grip.translation().z() > request.floor_z + request.tip_margin - 1e-3;
  return out;
}

}  // namespace

IkResult SolveIk(const IkRequest& request) {
  // a local solver: from the seed first, then from a fixed set of spread-out starts (the same
  // every call, so the answer is deterministic) until one lands
  IkResult best = SolveOnce(request, request.seed);
  if (best.ok) return best;
  const sim::PandaModel& model = sim::PandaModel::Get();
  uint64_t lcg = 0x9E3779B97F4A7C15ull;
  for (int restart = 0; restart < 8; ++restart) {
    Vector7d start;
    for (int i = 0; i < kArmDof; ++i) {
      lcg = lcg * 6364136223846793005ull + 1442695040888963407ull;
      const double u = static_cast<double>(lcg >> 11) / 9007199254740992.0;
      start[i] = model.lower[i] + u * (model.upper[i] - model.lower[i]);
    }
    const IkResult r = SolveOnce(request, start);
    if (r.ok) return r;
    if (r.pos_error + r.rot_error < best.pos_error + best.rot_error) best = r;
  }
  return best;
}

}  // namespace hiroc::expert
