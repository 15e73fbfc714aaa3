// Inverse kinematics for the Panda's grip_site with NLopt (SLSQP on analytic gradients): reach a
// target position and orientation inside the joint limits, keeping every link sample point a
// margin above the support surface, and staying close to a seed configuration.
#pragma once

#include <Eigen/Geometry>

#include "cpp/sim/panda.h"

namespace hiroc::expert {

struct IkRequest {
  Eigen::Isometry3d base = Eigen::Isometry3d::Identity();  // robot base in the world
  Eigen::Vector3d target_pos = Eigen::Vector3d::Zero();
  Eigen::Matrix3d target_rot = Eigen::Matrix3d::Identity();
  sim::Vector7d seed = sim::Vector7d::Zero();
  double floor_z = -1e9;       // support surface below the arm
  double margin = 0.03;        // clearance the elbow, wrist and flange keep above floor_z
  double tip_margin = 0.003;   // clearance of the grip site (the fingertips reach 4 mm past it)
  double rot_weight = 0.05;    // m² per unit of ||R − R*||²_F
  double seed_weight = 1e-4;   // pull toward the seed (picks the nearby solution)
  int max_evals = 300;
};

struct IkResult {
  sim::Vector7d q = sim::Vector7d::Zero();
  double pos_error = 0;  // m
  double rot_error = 0;  // rad
  double clearance = 0;  // lowest link sample point above floor_z (m)
  bool ok = false;       // within 1 cm, 0.1 rad and the margin
};

IkResult SolveIk(const IkRequest& request);

}  // namespace hiroc::expert
