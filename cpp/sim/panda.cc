#include "cpp/sim/panda.h"

#include <cmath>

namespace hiroc::sim {
namespace {

using Eigen::AngleAxisd;
using Eigen::Isometry3d;
using Eigen::Matrix3d;
using Eigen::Vector3d;

Isometry3d Frame(const Vector3d& pos, double rot_x, double rot_z = 0) {
  Isometry3d t = Isometry3d::Identity();
  t.translate(pos);
  t.rotate(AngleAxisd(rot_x, Vector3d::UnitX()));
  t.rotate(AngleAxisd(rot_z, Vector3d::UnitZ()));
  return t;
}

LinkInertia Link(double mass, const Vector3d& com, double diag) {
  return {mass, com, Matrix3d::Identity() * diag};
}

// Adds body b (com and inertia in a frame `t` of the accumulated link) to a.
void Merge(LinkInertia* a, const LinkInertia& b, const Isometry3d& t) {
  const Vector3d com_b = t * b.com;
  const Matrix3d rot_b = t.linear() * b.inertia * t.linear().transpose();
  const double m = a->mass + b.mass;
  const Vector3d com = (a->mass * a->com + b.mass * com_b) / m;
  auto shift = [](double mass, const Vector3d& d) {  // parallel-axis term
    return mass * (d.squaredNorm() * Matrix3d::Identity() - d * d.transpose());
  };
  a->inertia = a->inertia + shift(a->mass, a->com - com) + rot_b + shift(b.mass, com_b - com);
  a->mass = m;
  a->com = com;
}

PandaModel BuildLiberoPanda() {
  constexpr double kPi = 3.14159265358979323846;
  constexpr double k90 = kPi / 2;
  PandaModel m;
  m.parent_to_link[0] = Isometry3d::Identity();
  m.parent_to_link[1] = Frame({0, 0, 0.333}, 0);
  m.parent_to_link[2] = Frame({0, 0, 0}, -k90);
  m.parent_to_link[3] = Frame({0, -0.316, 0}, k90);
  m.parent_to_link[4] = Frame({0.0825, 0, 0}, k90);
  m.parent_to_link[5] = Frame({-0.0825, 0.384, 0}, -k90);
  m.parent_to_link[6] = Frame({0, 0, 0}, k90);
  m.parent_to_link[7] = Frame({0.088, 0, 0}, k90);

  m.links[0] = Link(4, {0, 0, 0.05}, 0.4);
  m.links[1] = Link(3, {0, 0, -0.07}, 0.3);
  m.links[2] = Link(3, {0, -0.1, 0}, 0.3);
  m.links[3] = Link(2, {0.04, 0, -0.05}, 0.2);
  m.links[4] = Link(2, {-0.04, 0.05, 0}, 0.2);
  m.links[5] = Link(2, {0, 0, -0.15}, 0.2);
  m.links[6] = Link(1.5, {0.06, 0, 0}, 0.1);
  m.links[7] = Link(0.5, {0, 0, 0.08}, 0.05);

  // right_hand: link7 + 0.1065 z, yaw -45°; right_gripper: a further -90° about z.
  m.link7_to_hand = Frame({0, 0, 0.1065}, 0, -kPi / 4);
  const Isometry3d& hand = m.link7_to_hand;
  m.link7_to_gripper = Frame({0, 0, 0.1065}, 0, -3 * kPi / 4);
  m.link7_to_grip = m.link7_to_gripper * Frame({0, 0, 0.097}, 0);
  Merge(&m.links[7], Link(0.5, Vector3d::Zero(), 0.05), hand);
  LinkInertia gripper{0.3, {0, 0, 0.17}, Vector3d(0.09, 0.07, 0.05).asDiagonal()};
  Merge(&m.links[7], gripper, m.link7_to_gripper * Frame(Vector3d::Zero(), k90));
  m.link7_without_fingers = m.links[7];
  for (double side : {-1.0, 1.0}) {  // fingers lumped at mid-stroke, where their simulated bodies sit
    Merge(&m.links[7], LinkInertia{m.finger_mass, {side * 0.029, 0, 0.077}, Matrix3d::Zero()},
          m.link7_to_gripper);
  }

  m.lower << -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973;
  m.upper << 2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973;
  m.damping << 0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01;
  m.torque_limit << 80, 80, 80, 80, 80, 12, 12;
  m.init_q << 0, -0.161037389, 0, -2.44459747, 0, 2.22675220, kPi / 4;
  return m;
}

}  // namespace

const PandaModel& PandaModel::Get() {
  static const PandaModel model = BuildLiberoPanda();
  return model;
}

void ForwardKinematics(const PandaModel& model, const Isometry3d& base, const Vector7d& q,
                       PandaKinematics* kin) {
  kin->link[0] = base;
  for (int i = 1; i <= kArmDof; ++i) {
    kin->link[i] = kin->link[i - 1] * model.parent_to_link[i];
    kin->axis[i - 1] = kin->link[i].linear().col(2);
    kin->link[i].rotate(AngleAxisd(q[i - 1], Vector3d::UnitZ()));
  }
  kin->grip = kin->link[kArmDof] * model.link7_to_grip;
}

Eigen::Matrix<double, 3, kArmDof> PointJacobian(const PandaKinematics& kin, int link,
                                                const Vector3d& point_world) {
  Eigen::Matrix<double, 3, kArmDof> j = Eigen::Matrix<double, 3, kArmDof>::Zero();
  for (int i = 0; i < link; ++i) {
    j.col(i) = kin.axis[i].cross(point_world - kin.link[i + 1].translation());
  }
  return j;
}

Jacobian GripJacobian(const PandaKinematics& kin) {
  Jacobian j;
  j.topRows<3>() = PointJacobian(kin, kArmDof, kin.grip.translation());
  for (int i = 0; i < kArmDof; ++i) j.block<3, 1>(3, i) = kin.axis[i];
  return j;
}

Matrix7d MassMatrix(const PandaModel& model, const PandaKinematics& kin) {
  Matrix7d mass = Matrix7d::Zero();
  for (int l = 1; l <= kArmDof; ++l) {
    const LinkInertia& body = model.links[l];
    const Matrix3d& rot = kin.link[l].linear();
    const auto jv = PointJacobian(kin, l, kin.link[l] * body.com);
    Eigen::Matrix<double, 3, kArmDof> jw = Eigen::Matrix<double, 3, kArmDof>::Zero();
    for (int i = 0; i < l; ++i) jw.col(i) = kin.axis[i];
    const Matrix3d inertia_world = rot * body.inertia * rot.transpose();
    mass.noalias() += body.mass * jv.transpose() * jv + jw.transpose() * inertia_world * jw;
  }
  return mass;
}

Vector7d BiasForces(const PandaModel& model, const PandaKinematics& kin, const Vector7d& qd,
                    const Vector3d& gravity) {
  // forward pass in world coordinates; gravity enters as an upward base acceleration
  std::array<Vector3d, kArmDof + 1> force, moment, com;
  Vector3d omega = Vector3d::Zero(), alpha = Vector3d::Zero(), acc = -gravity;
  Vector3d origin = kin.link[0].translation();
  for (int l = 1; l <= kArmDof; ++l) {
    const Vector3d p = kin.link[l].translation();
    const Vector3d r = p - origin;
    acc += alpha.cross(r) + omega.cross(omega.cross(r));
    const Vector3d z = kin.axis[l - 1];
    alpha += omega.cross(z * qd[l - 1]);
    omega += z * qd[l - 1];
    origin = p;
    const LinkInertia& body = model.links[l];
    com[l] = kin.link[l] * body.com;
    const Vector3d rc = com[l] - p;
    const Vector3d acc_com = acc + alpha.cross(rc) + omega.cross(omega.cross(rc));
    const Matrix3d& rot = kin.link[l].linear();
    const Matrix3d inertia = rot * body.inertia * rot.transpose();
    force[l] = body.mass * acc_com;
    moment[l] = inertia * alpha + omega.cross(inertia * omega);
  }
  // backward pass: wrench each joint carries, about its origin
  Vector7d tau;
  Vector3d f = Vector3d::Zero(), n = Vector3d::Zero();
  for (int l = kArmDof; l >= 1; --l) {
    const Vector3d p = kin.link[l].translation();
    if (l < kArmDof) n += (kin.link[l + 1].translation() - p).cross(f);
    n += moment[l] + (com[l] - p).cross(force[l]);
    f += force[l];
    tau[l - 1] = kin.axis[l - 1].dot(n);
  }
  return tau;
}

}  // namespace hiroc::sim
