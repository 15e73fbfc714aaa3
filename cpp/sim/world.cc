#include "cpp/sim/world.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <mutex>
#include <stdexcept>

// ODE's quickstep shuffles its constraint rows with dRandInt(), which reads one process-wide
// seed: worlds stepping in parallel threads would race on it and stop being reproducible. These
// definitions take precedence over libode's (it calls them through its PLT) and keep the
// generator per thread; each World seeds it from its own step counter before every substep.
namespace {
thread_local unsigned long ode_seed = 0;
}  // namespace

extern "C" {
__attribute__((visibility("default"))) unsigned long dRand() {
  ode_seed = (1664525UL * ode_seed + 1013904223UL) & 0xffffffffUL;
  return ode_seed;
}
__attribute__((visibility("default"))) unsigned long dRandGetSeed() { return ode_seed; }
__attribute__((visibility("default"))) void dRandSetSeed(unsigned long s) { ode_seed = s; }
__attribute__((visibility("default"))) int dRandInt(int n) {
  // the top bits of the LCG are the random ones
  return static_cast<int>((static_cast<unsigned long long>(dRand()) * n) >> 32);
}
}

namespace hiroc::sim {

// What a geom belongs to, for contact filtering, touch flags and the grasp check.
struct GeomInfo {
  int owner = World::kScenery;  // object index, kRobot or kScenery
  int finger = -1;              // 0 / 1 for the two finger pads
  double friction = 1.0;
  dBodyID body = nullptr;
  int index = 0;  // creation order: contacts are processed in this order, not ODE's list order
  const Appearance* look = nullptr;
};

const Appearance& RobotLinkLook() {
  static const Appearance look{"panda_link", {0.9f, 0.9f, 0.88f}, "plastic"};
  return look;
}
const Appearance& RobotHandLook() {
  static const Appearance look{"panda_hand", {0.2f, 0.2f, 0.22f}, "plastic"};
  return look;
}
const Appearance& FingerPadLook() {
  static const Appearance look{"finger_pad", {0.05f, 0.05f, 0.05f}, ""};
  return look;
}
const Appearance& TableLook() {
  static const Appearance look{"table", {0.62f, 0.46f, 0.3f}, "table"};
  return look;
}

namespace {

using Eigen::Isometry3d;
using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;

constexpr unsigned kStaticBit = 1u, kRobotBit = 2u, kObjectBit = 4u;
constexpr int kMaxContacts = 4;
// pos, quat (w x y z), linear and angular velocity, awake flag, rest counter
constexpr int kBodyStateSize = 15;
// An object resting this long (substeps) below these speeds sleeps until something touches it.
constexpr int kSleepSubsteps = 50;
constexpr double kSleepLinear = 0.005, kSleepAngular = 0.05;

void EnsureOde() {
  static std::once_flag once;
  std::call_once(once, [] { dInitODE2(0); });
  // ODE's collision code needs per-thread data, freed when the thread ends
  struct ThreadData {
    ThreadData() { dAllocateODEDataForThread(dAllocateMaskAll); }
    ~ThreadData() { dCleanupODEAllDataForThread(); }
  };
  thread_local ThreadData thread_data;
}

void ToOde(const Matrix3d& r, dMatrix3 out) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out[i * 4 + j] = r(i, j);
    out[i * 4 + 3] = 0;
  }
}

Isometry3d BodyPose(dBodyID body) {
  const dReal* p = dBodyGetPosition(body);
  const dReal* r = dBodyGetRotation(body);
  Isometry3d t = Isometry3d::Identity();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) t.linear()(i, j) = r[i * 4 + j];
    t.translation()[i] = p[i];
  }
  return t;
}

void SetBodyPose(dBodyID body, const Isometry3d& pose) {
  dMatrix3 r;
  ToOde(pose.linear(), r);
  dBodySetPosition(body, pose.translation().x(), pose.translation().y(), pose.translation().z());
  dBodySetRotation(body, r);
  dBodySetLinearVel(body, 0, 0, 0);
  dBodySetAngularVel(body, 0, 0, 0);
  dBodyEnable(body);
}

// Arm collision shapes in each link frame (capsules along the link's bone), sized from the
// Panda's published dimensions; link 7's entry is the flange.
struct LinkShape {
  int link;
  Shape shape;
};

Shape Capsule(double radius, double half, const Vector3d& center, const Quaterniond& rot) {
  Shape s;
  s.type = ShapeType::kCapsule;
  s.size = {radius, half, 0};
  s.pos = center;
  s.rot = rot;
  return s;
}

Shape Box(const Vector3d& half, const Vector3d& center) {
  Shape s;
  s.type = ShapeType::kBox;
  s.size = half;
  s.pos = center;
  return s;
}

std::vector<LinkShape> ArmShapes() {
  const Quaterniond along_y(Eigen::AngleAxisd(M_PI / 2, Vector3d::UnitX()));
  const Quaterniond along_x(Eigen::AngleAxisd(M_PI / 2, Vector3d::UnitY()));
  const Quaterniond along_z = Quaterniond::Identity();
  return {
      {1, Capsule(0.07, 0.07, {0, 0, -0.14}, along_z)},
      {2, Capsule(0.07, 0.07, {0, -0.1, 0}, along_y)},
      {3, Capsule(0.065, 0.05, {0, 0, -0.1}, along_z)},
      {4, Capsule(0.065, 0.03, {0, 0, 0}, along_z)},
      {4, Capsule(0.06, 0.06, {-0.07, 0.11, 0}, along_y)},
      {5, Capsule(0.06, 0.07, {0, 0, -0.17}, along_z)},
      {6, Capsule(0.055, 0.035, {0.045, 0, 0}, along_x)},
      {7, Capsule(0.045, 0.035, {0, 0, 0.055}, along_z)},
  };
}

// Shape volume and inertia for mass distribution (uniform density over a part's shapes).
void AddShapeMass(const Shape& s, dMass* total) {
  dMass m;
  switch (s.type) {
    case ShapeType::kBox:
      dMassSetBox(&m, 1.0, 2 * s.size.x(), 2 * s.size.y(), 2 * s.size.z());
      break;
    case ShapeType::kCapsule:
      dMassSetCapsule(&m, 1.0, 3, s.size.x(), 2 * s.size.y());
      break;
    case ShapeType::kSphere:
      dMassSetSphere(&m, 1.0, s.size.x());
      break;
  }
  dMatrix3 r;
  ToOde(s.rot.toRotationMatrix(), r);
  dMassRotate(&m, r);
  dMassTranslate(&m, s.pos.x(), s.pos.y(), s.pos.z());
  dMassAdd(total, &m);
}

// A body for `part` at `part_pose`, its mass spread over its shapes; returns body->part offset.
dBodyID MakeBody(dWorldID world, const Part& part, const Isometry3d& part_pose,
                 Isometry3d* body_to_part) {
  dMass mass;
  dMassSetZero(&mass);
  for (const Shape& s : part.shapes) AddShapeMass(s, &mass);
  if (mass.mass <= 0) throw std::invalid_argument("part '" + part.name + "' has no volume");
  dMassAdjust(&mass, std::max(part.mass, 1e-3));
  const Vector3d com(mass.c[0], mass.c[1], mass.c[2]);
  dMassTranslate(&mass, -com.x(), -com.y(), -com.z());
  dBodyID body = dBodyCreate(world);
  dBodySetMass(body, &mass);
  *body_to_part = Isometry3d::Identity();
  body_to_part->translation() = -com;
  SetBodyPose(body, part_pose * body_to_part->inverse());
  return body;
}

}  // namespace

World::World(const WorldConfig& config)
    : config_(config), model_(PandaModel::Get()), osc_(config.osc) {
  if (config.timestep <= 0 || config.substeps < 1 || config.solver_iterations < 1) {
    throw std::invalid_argument("WorldConfig: timestep > 0, substeps >= 1 and iterations >= 1");
  }
  EnsureOde();
  world_ = dWorldCreate();
  dWorldSetGravity(world_, gravity_.x(), gravity_.y(), gravity_.z());
  dWorldSetERP(world_, config.erp);
  dWorldSetCFM(world_, config.cfm);
  dWorldSetQuickStepNumIterations(world_, config.solver_iterations);
  dWorldSetContactMaxCorrectingVel(world_, 0.5);
  dWorldSetContactSurfaceLayer(world_, 0.0005);
  // ODE's default threading implementation is one process-wide object: worlds stepped from
  // different threads would share it and crash, so each world gets its own
  threading_ = dThreadingAllocateSelfThreadedImplementation();
  dWorldSetStepThreadingImplementation(world_, dThreadingImplementationGetFunctions(threading_),
                                       threading_);
  space_ = dSimpleSpaceCreate(nullptr);
  contacts_ = dJointGroupCreate(0);
}

World::~World() {
  dJointGroupDestroy(contacts_);
  dSpaceDestroy(space_);
  dWorldSetStepThreadingImplementation(world_, nullptr, nullptr);
  dThreadingFreeImplementation(threading_);
  dWorldDestroy(world_);
}

dSpaceID World::SpaceFor(int owner) {
  // one sub-space per owner: the broad phase pairs owners first, and never tests an owner's
  // own geoms against each other
  const size_t slot = ContactSlot(owner);
  if (spaces_.size() <= slot) spaces_.resize(slot + 1, nullptr);
  if (!spaces_[slot]) spaces_[slot] = dSimpleSpaceCreate(space_);
  return spaces_[slot];
}

dGeomID World::AddShape(const Shape& shape, dBodyID body, const Isometry3d& frame_in_body,
                        const Isometry3d& world, GeomInfo info) {
  dGeomID g = nullptr;
  switch (shape.type) {
    case ShapeType::kBox:
      g = dCreateBox(SpaceFor(info.owner), 2 * shape.size.x(), 2 * shape.size.y(), 2 * shape.size.z());
      break;
    case ShapeType::kCapsule:
      g = dCreateCapsule(SpaceFor(info.owner), shape.size.x(), 2 * shape.size.y());
      break;
    case ShapeType::kSphere:
      g = dCreateSphere(SpaceFor(info.owner), shape.size.x());
      break;
  }
  Isometry3d local = Isometry3d::Identity();
  local.translate(shape.pos);
  local.rotate(shape.rot);
  dMatrix3 r;
  if (body) {
    const Isometry3d offset = frame_in_body * local;
    dGeomSetBody(g, body);
    ToOde(offset.linear(), r);
    dGeomSetOffsetRotation(g, r);
    dGeomSetOffsetPosition(g, offset.translation().x(), offset.translation().y(),
                           offset.translation().z());
  } else {
    const Isometry3d pose = world * local;
    ToOde(pose.linear(), r);
    dGeomSetRotation(g, r);
    dGeomSetPosition(g, pose.translation().x(), pose.translation().y(), pose.translation().z());
  }
  const unsigned category = !body ? kStaticBit : info.owner == kRobot ? kRobotBit : kObjectBit;
  dGeomSetCategoryBits(g, category);
  // static never meets static; the robot never collides with itself
  dGeomSetCollideBits(g, category == kStaticBit  ? kRobotBit | kObjectBit
                         : category == kRobotBit ? kStaticBit | kObjectBit
                                                 : kStaticBit | kRobotBit | kObjectBit);
  VisualShape visual;
  visual.frame = body ? frame_in_body * local : world * local;
  visual.shape = shape;
  visual.shape.pos.setZero();
  visual.shape.rot.setIdentity();
  visual.owner = info.owner;
  visual.look = info.look;
  visuals_.push_back({body, visual});
  info.body = body;
  info.index = static_cast<int>(geom_infos_.size());
  geom_infos_.push_back(std::make_unique<GeomInfo>(info));
  dGeomSetData(g, geom_infos_.back().get());
  return g;
}

void World::AddStaticBox(const Vector3d& half, const Vector3d& center, double friction,
                         const Appearance& look) {
  GeomInfo info;
  info.friction = friction;
  info.look = &look;
  AddShape(Box(half, Vector3d::Zero()), nullptr, Isometry3d::Identity(),
           Isometry3d(Eigen::Translation3d(center)), info);
}

void World::AddGroundPlane(double z, double friction) {
  dGeomID g = dCreatePlane(SpaceFor(kScenery), 0, 0, 1, z);
  dGeomSetCategoryBits(g, kStaticBit);
  dGeomSetCollideBits(g, kRobotBit | kObjectBit);
  GeomInfo info;
  info.friction = friction;
  info.index = static_cast<int>(geom_infos_.size());
  geom_infos_.push_back(std::make_unique<GeomInfo>(info));
  dGeomSetData(g, geom_infos_.back().get());
}

void World::PlaceRobot(const Vector3d& base_pos, bool mounted) {
  if (built_robot_) throw std::logic_error("PlaceRobot called twice");
  base_pos_ = base_pos;
  base_ = Isometry3d(Eigen::Translation3d(base_pos));
  GeomInfo robot;
  robot.owner = kRobot;
  robot.look = &RobotLinkLook();
  // link0 and the pedestal are static (docs/reference/panda.md §5: mount boxes in the base frame)
  AddShape(Capsule(0.09, 0.03, {0, 0, 0.1}, Quaterniond::Identity()), nullptr,
           Isometry3d::Identity(), base_, robot);
  if (mounted) {
    AddShape(Box({0.11, 0.2, 0.265}, {-0.325, 0, -0.37}), nullptr, Isometry3d::Identity(), base_,
             robot);
    AddShape(Box({0.385, 0.35, 0.155}, {-0.1225, 0, -0.748}), nullptr, Isometry3d::Identity(),
             base_, robot);
    AddShape(Box({0.18, 0.18, 0.31}, {-0.02, 0, -0.28}), nullptr, Isometry3d::Identity(), base_,
             robot);
  }
  BuildRobot();
  built_robot_ = true;
  contact_stride_ = 2;
  contact_.assign(4, 0);
}

void World::BuildRobot() {
  // Hinges are attached at mid-range, so ODE's (-pi, pi] angle covers joint 6's 3.77 rad span.
  hinge_zero_ = 0.5 * (model_.lower + model_.upper);
  PandaKinematics kin;
  ForwardKinematics(model_, base_, hinge_zero_, &kin);
  const std::vector<LinkShape> shapes = ArmShapes();
  GeomInfo robot;
  robot.owner = kRobot;
  robot.look = &RobotLinkLook();
  for (int l = 1; l <= kArmDof; ++l) {
    const LinkInertia& li = l == kArmDof ? model_.link7_without_fingers : model_.links[l];
    dMass m;
    dMassSetParameters(&m, li.mass, 0, 0, 0, li.inertia(0, 0), li.inertia(1, 1), li.inertia(2, 2),
                       li.inertia(0, 1), li.inertia(0, 2), li.inertia(1, 2));
    dBodyID body = dBodyCreate(world_);
    dBodySetMass(body, &m);
    Isometry3d com = Isometry3d::Identity();
    com.translation() = li.com;
    SetBodyPose(body, kin.link[l] * com);
    links_.push_back(body);
    link_com_.push_back(com);
    for (const LinkShape& ls : shapes) {
      if (ls.link == l) AddShape(ls.shape, body, com.inverse(), Isometry3d::Identity(), robot);
    }
    dJointID hinge = dJointCreateHinge(world_, nullptr);
    dJointAttach(hinge, body, l == 1 ? nullptr : links_[l - 2]);
    const Vector3d anchor = kin.link[l].translation();
    const Vector3d axis = kin.axis[l - 1];
    dJointSetHingeAnchor(hinge, anchor.x(), anchor.y(), anchor.z());
    dJointSetHingeAxis(hinge, axis.x(), axis.y(), axis.z());
    dJointSetHingeParam(hinge, dParamLoStop, model_.lower[l - 1] - hinge_zero_[l - 1]);
    dJointSetHingeParam(hinge, dParamHiStop, model_.upper[l - 1] - hinge_zero_[l - 1]);
    hinges_.push_back(hinge);
  }
  // hand: a box across the finger axis (robosuite's right_gripper frame: fingers slide along x)
  const Isometry3d link7_com_inv = link_com_.back().inverse();
  robot.look = &RobotHandLook();
  AddShape(Box({0.1, 0.03, 0.028}, {0, 0, 0.03}), links_.back(),
           link7_com_inv * model_.link7_to_gripper, Isometry3d::Identity(), robot);

  // fingers: robosuite's leftfinger/rightfinger frames at z 0.0524, yawed +90°, sliding along
  // their local +y; q1 in [0, 0.04] (left), q2 in [-0.04, 0] (right); attached closed (q = 0).
  const Isometry3d link7_pose = kin.link[kArmDof];
  for (int f = 0; f < 2; ++f) {
    const double side = f == 0 ? 1.0 : -1.0;  // local y of the pad's inner face direction
    const Isometry3d frame = FingerFrame(link7_pose, 0);
    Part finger;
    finger.name = f == 0 ? "left_finger" : "right_finger";
    finger.mass = model_.finger_mass;
    finger.shapes = {Box({0.009, 0.005, 0.012}, {0, side * 0.0045, 0.037}),   // pad
                     Box({0.01, 0.006, 0.016}, {0, side * 0.0125, 0.016})};  // finger body
    fingers_[f] = MakeBody(world_, finger, frame, &finger_body_to_frame_[f]);
    GeomInfo info = robot;
    info.friction = config_.finger_friction;
    info.finger = f;
    info.look = &FingerPadLook();
    AddShape(finger.shapes[0], fingers_[f], finger_body_to_frame_[f], Isometry3d::Identity(), info);
    info.finger = -1;
    info.look = &RobotLinkLook();
    AddShape(finger.shapes[1], fingers_[f], finger_body_to_frame_[f], Isometry3d::Identity(), info);
    dJointID slider = dJointCreateSlider(world_, nullptr);
    dJointAttach(slider, fingers_[f], links_.back());
    const Vector3d axis = frame.linear().col(1);
    dJointSetSliderAxis(slider, axis.x(), axis.y(), axis.z());
    dJointSetSliderParam(slider, dParamLoStop, f == 0 ? 0.0 : -model_.finger_open);
    dJointSetSliderParam(slider, dParamHiStop, f == 0 ? model_.finger_open : 0.0);
    sliders_[f] = slider;
  }
  dynamic_bodies_.assign(links_.begin(), links_.end());
  dynamic_bodies_.push_back(fingers_[0]);
  dynamic_bodies_.push_back(fingers_[1]);
  rest_count_.assign(dynamic_bodies_.size(), 0);
  SetArm(model_.init_q, model_.finger_init);
}

int World::AddObject(const std::string& name, const ObjectModel& model, const Isometry3d& pose) {
  if (!built_robot_) throw std::logic_error("PlaceRobot before AddObject");
  const int index = num_objects();
  ObjectInstance inst;
  inst.name = name;
  inst.model = &model;
  inst.base_pose = pose;
  GeomInfo info;
  info.owner = index;
  info.friction = model.friction;
  for (size_t p = 0; p < model.parts.size(); ++p) {
    const Part& part = model.parts[p];
    Isometry3d body_to_part = Isometry3d::Identity();
    dBodyID body = nullptr;
    if (!(model.fixture && p == 0)) {
      body = MakeBody(world_, part, pose, &body_to_part);
      dynamic_bodies_.push_back(body);
      rest_count_.push_back(0);
    }
    info.look = &part.appearance;
    for (const Shape& s : part.shapes) AddShape(s, body, body_to_part, pose, info);
    inst.bodies.push_back(body);
    inst.body_to_part.push_back(body_to_part);
  }
  for (const JointDef& j : model.joints) {
    dBodyID body = inst.bodies.at(j.part);
    const Vector3d axis = pose.linear() * j.axis;
    dJointID joint;
    if (j.type == JointType::kSlide) {
      joint = dJointCreateSlider(world_, nullptr);
      dJointAttach(joint, body, nullptr);
      dJointSetSliderAxis(joint, axis.x(), axis.y(), axis.z());
      dJointSetSliderParam(joint, dParamLoStop, j.lower);
      dJointSetSliderParam(joint, dParamHiStop, j.upper);
    } else {
      joint = dJointCreateHinge(world_, nullptr);
      dJointAttach(joint, body, nullptr);
      const Vector3d anchor = pose * j.anchor;
      dJointSetHingeAnchor(joint, anchor.x(), anchor.y(), anchor.z());
      dJointSetHingeAxis(joint, axis.x(), axis.y(), axis.z());
      dJointSetHingeParam(joint, dParamLoStop, j.lower);
      dJointSetHingeParam(joint, dParamHiStop, j.upper);
    }
    inst.joints.push_back(joint);
  }
  objects_.push_back(std::move(inst));
  contact_stride_ = num_objects() + 2;
  contact_.assign(contact_stride_ * contact_stride_, 0);
  return index;
}

void World::SetArm(const Vector7d& q, double finger) {
  PandaKinematics kin;
  ForwardKinematics(model_, base_, q, &kin);
  for (int l = 1; l <= kArmDof; ++l) SetBodyPose(links_[l - 1], kin.link[l] * link_com_[l - 1]);
  for (int f = 0; f < 2; ++f) {
    const double q_f = f == 0 ? std::abs(finger) : -std::abs(finger);
    SetBodyPose(fingers_[f],
                FingerFrame(kin.link[kArmDof], q_f) * finger_body_to_frame_[f].inverse());
  }
  Release();
  gripper_state_[0] = gripper_state_[1] = 0;
  gripper_sign_ = 0;
  ReadArm();
  osc_.Reset(kin_, q_);
}

void World::SetObjectPose(int object, const Isometry3d& pose) {
  ObjectInstance& inst = objects_.at(object);
  if (inst.model->fixture) throw std::invalid_argument("fixture '" + inst.name + "' is welded");
  SetBodyPose(inst.bodies[0], pose * inst.body_to_part[0].inverse());
}

void World::SetJointPosition(int object, int joint, double q) {
  ObjectInstance& inst = objects_.at(object);
  const JointDef& j = inst.model->joints.at(joint);
  Isometry3d motion = Isometry3d::Identity();
  if (j.type == JointType::kSlide) {
    motion.translation() = j.axis * q;
  } else {
    motion.translate(j.anchor);
    motion.rotate(Eigen::AngleAxisd(q, j.axis));
    motion.translate(-j.anchor);
  }
  SetBodyPose(inst.bodies[j.part], inst.base_pose * motion * inst.body_to_part[j.part].inverse());
}

Isometry3d World::FingerFrame(const Isometry3d& link7_pose, double q) const {
  // both finger frames coincide at q = 0 and slide along their local y
  Isometry3d frame = link7_pose * model_.link7_to_gripper;
  frame.translate(Vector3d(0, 0, 0.0524));
  frame.rotate(Eigen::AngleAxisd(M_PI / 2, Vector3d::UnitZ()));
  frame.translate(Vector3d(0, q, 0));
  return frame;
}

void World::ClearHistory() {
  Release();
  // the last weld's poses are part of the state: a reset would otherwise carry them over
  std::fill(std::begin(grasp_attach_poses_), std::end(grasp_attach_poses_), 0.0);
  std::fill(std::begin(weld_fingers_), std::end(weld_fingers_), 0.0);
  step_count_ = 0;
  std::fill(rest_count_.begin(), rest_count_.end(), 0);
}

double World::finger_q(int i) const { return dJointGetSliderPosition(sliders_[i]); }

int World::FindObject(const std::string& name) const {
  for (int i = 0; i < num_objects(); ++i) {
    if (objects_[i].name == name) return i;
  }
  return -1;
}

Isometry3d World::PartPose(int object, int part) const {
  const ObjectInstance& inst = objects_.at(object);
  dBodyID body = inst.bodies.at(part);
  if (!body) return inst.base_pose;
  return BodyPose(body) * inst.body_to_part[part];
}

Isometry3d World::DynamicBodyPose(int body) const { return BodyPose(dynamic_bodies_.at(body)); }

std::vector<VisualShape> World::VisualShapes() const {
  std::vector<VisualShape> out;
  out.reserve(visuals_.size());
  for (const auto& [body, visual] : visuals_) {
    out.push_back(visual);
    if (body) {
      const auto it = std::find(dynamic_bodies_.begin(), dynamic_bodies_.end(), body);
      out.back().body = static_cast<int>(it - dynamic_bodies_.begin());
    }
  }
  return out;
}

Vector3d World::ObjectVelocity(int object) const {
  dBodyID body = objects_.at(object).bodies[0];
  if (!body) return Vector3d::Zero();
  const dReal* v = dBodyGetLinearVel(body);
  return {v[0], v[1], v[2]};
}

double World::JointPosition(int object, int joint) const {
  const ObjectInstance& inst = objects_.at(object);
  dJointID j = inst.joints.at(joint);
  return inst.model->joints[joint].type == JointType::kSlide ? dJointGetSliderPosition(j)
                                                              : dJointGetHingeAngle(j);
}

bool World::InContact(int a, int b) const {
  return contact_[ContactSlot(a) * contact_stride_ + ContactSlot(b)] != 0;
}

bool World::FingerTouching(int object) const {
  return pad_touch_[0] == object || pad_touch_[1] == object;
}

void World::ReadArm() {
  for (int i = 0; i < kArmDof; ++i) {
    q_[i] = hinge_zero_[i] + dJointGetHingeAngle(hinges_[i]);
    qd_[i] = dJointGetHingeAngleRate(hinges_[i]);
  }
  ForwardKinematics(model_, base_, q_, &kin_);
}

void World::NearCallback(void* data, dGeomID a, dGeomID b) {
  if (dGeomIsSpace(a) || dGeomIsSpace(b)) {
    dSpaceCollide2(a, b, data, &World::NearCallback);
    return;
  }
  static_cast<World*>(data)->candidates_.emplace_back(a, b);
}

void World::CollideAll() {
  // ODE hands pairs over in the order of its space lists, which every geom move reshuffles;
  // sorting them by creation order keeps contacts, and so the solver, a function of the state
  candidates_.clear();
  dSpaceCollide(space_, this, &World::NearCallback);
  auto index = [](dGeomID g) { return static_cast<const GeomInfo*>(dGeomGetData(g))->index; };
  for (auto& [a, b] : candidates_) {
    if (index(a) > index(b)) std::swap(a, b);
  }
  std::sort(candidates_.begin(), candidates_.end(), [&](const auto& x, const auto& y) {
    return std::make_pair(index(x.first), index(x.second)) <
           std::make_pair(index(y.first), index(y.second));
  });
  for (const auto& [a, b] : candidates_) Collide(a, b);
}

void World::Collide(dGeomID a, dGeomID b) {
  const GeomInfo* ia = static_cast<const GeomInfo*>(dGeomGetData(a));
  const GeomInfo* ib = static_cast<const GeomInfo*>(dGeomGetData(b));
  if (ia->owner == ib->owner && ia->owner >= 0) return;  // parts of one object or fixture
  const bool awake_a = ia->body && dBodyIsEnabled(ia->body);
  const bool awake_b = ib->body && dBodyIsEnabled(ib->body);
  // two sleeping (or static) geoms make no contact joint; their flag is recomputed only when
  // ClearContactFlags cleared it (an owner of the pair has an awake part)
  const bool still = !awake_a && !awake_b;
  if (still && !collide_sleeping_ && !owner_awake_[ContactSlot(ia->owner)] &&
      !owner_awake_[ContactSlot(ib->owner)]) {
    return;
  }
  if (ia->body && ib->body && dAreConnectedExcluding(ia->body, ib->body, dJointTypeContact)) {
    return;  // jointed neighbours (a drawer and its cabinet's moving siblings are not)
  }
  dContact contact[kMaxContacts];
  const int n = dCollide(a, b, kMaxContacts, &contact[0].geom, sizeof(dContact));
  if (n == 0) return;
  const double mu = std::max(ia->friction, ib->friction);  // MuJoCo mixes friction by max
  // the weld replaces the grip: contacts between the hand and what it holds would only fight it
  const bool welded = grasp_body_ && (ia->owner == kRobot || ib->owner == kRobot) &&
                      (ia->body == grasp_body_ || ib->body == grasp_body_);
  for (int i = 0; i < (welded || still ? 0 : n); ++i) {
    dSurfaceParameters& s = contact[i].surface;
    s.mode = dContactApprox1 | dContactSoftCFM | dContactSoftERP;
    s.mu = mu;
    s.soft_erp = config_.erp;
    s.soft_cfm = config_.contact_cfm;
    dJointID c = dJointCreateContact(world_, contacts_, &contact[i]);
    dJointAttach(c, ia->body, ib->body);
  }
  const int sa = ContactSlot(ia->owner), sb = ContactSlot(ib->owner);
  contact_[sa * contact_stride_ + sb] = contact_[sb * contact_stride_ + sa] = 1;
  // pad contacts on the inner face (toward the other finger) count for the grasp check
  for (int side = 0; side < 2; ++side) {
    const GeomInfo* pad = side == 0 ? ia : ib;
    const GeomInfo* other = side == 0 ? ib : ia;
    if (pad->finger < 0 || other->owner < 0 || !other->body) continue;
    const Vector3d pad_pos = BodyPose(fingers_[pad->finger]).translation();
    const Vector3d other_pad = BodyPose(fingers_[1 - pad->finger]).translation();
    const Vector3d inward = (other_pad - pad_pos).normalized();
    // the contact must be on the pad's inner face and push along the closing axis
    const Vector3d point(contact[0].geom.pos[0], contact[0].geom.pos[1], contact[0].geom.pos[2]);
    const Vector3d normal(contact[0].geom.normal[0], contact[0].geom.normal[1],
                          contact[0].geom.normal[2]);
    if ((point - pad_pos).dot(inward) > 0.003 && std::abs(normal.dot(inward)) > 0.25) {
      pad_touch_[pad->finger] = other->owner;
      pad_body_[pad->finger] = other->body;
    }
  }
}

void World::Attach(dBodyID body, int object) {
  grasp_joint_ = dJointCreateFixed(world_, nullptr);
  dJointAttach(grasp_joint_, links_.back(), body);
  dJointSetFixed(grasp_joint_);
  dJointSetFeedback(grasp_joint_, &grasp_feedback_);
  for (int k = 0; k < 2; ++k) {
    dBodyID b = k == 0 ? links_.back() : body;
    std::memcpy(grasp_attach_poses_ + 7 * k, dBodyGetPosition(b), 3 * sizeof(double));
    std::memcpy(grasp_attach_poses_ + 7 * k + 3, dBodyGetQuaternion(b), 4 * sizeof(double));
  }
  grasp_object_ = object;
  grasp_body_ = body;
  weld_fingers_[0] = finger_q(0);
  weld_fingers_[1] = finger_q(1);
}

void World::Release() {
  if (grasp_joint_) dJointDestroy(grasp_joint_);
  grasp_joint_ = nullptr;
  grasp_object_ = -1;
  grasp_body_ = nullptr;
  grasp_count_ = 0;
}

void World::UpdateGrasp() {
  if (!config_.grasp_assist) return;
  if (grasp_joint_) {
    if (gripper_sign_ < 0) Release();
    return;
  }
  const bool pinched = gripper_sign_ > 0 && pad_body_[0] && pad_body_[0] == pad_body_[1];
  grasp_count_ = pinched ? grasp_count_ + 1 : 0;
  if (grasp_count_ >= config_.grasp_hold_substeps) Attach(pad_body_[0], pad_touch_[0]);
}

void World::Substep() {
  ReadArm();
  Vector7d tau = osc_.Torques(model_, kin_, q_, qd_, gravity_);
  if (!tau.allFinite()) {  // a degenerate state: report a fault rather than feed ODE NaNs
    torque_fault_ = true;
    return;
  }
  for (int i = 0; i < kArmDof; ++i) {
    dJointAddHingeTorque(hinges_[i], tau[i] - model_.damping[i] * qd_[i]);
  }
  // robosuite's gripper: c moves 0.01 per substep toward the commanded side; the finger targets
  // are servoed with kp 1000 / damping 100 (time constant 0.1 s), force-limited to 20 N. ODE's
  // joint motor solves that velocity target implicitly. While the grasp assist holds an object
  // (its contacts with the hand are off) the fingers stay where they closed on it.
  double target[2] = {0.02 + 0.02 * gripper_state_[0], -0.02 + 0.02 * gripper_state_[1]};
  if (grasp_joint_) std::copy(weld_fingers_, weld_fingers_ + 2, target);
  for (int f = 0; f < 2; ++f) {
    const double sign = f == 0 ? -1.0 : 1.0;
    gripper_state_[f] = std::clamp(gripper_state_[f] + sign * 0.01 * gripper_sign_, -1.0, 1.0);
    dJointSetSliderParam(sliders_[f], dParamVel, 10.0 * (target[f] - finger_q(f)));
    dJointSetSliderParam(sliders_[f], dParamFMax, 20.0);
  }
  // fixture joint damping as a velocity-zeroing motor whose force grows with speed (stable for
  // light parts, where explicit damping would not be)
  for (ObjectInstance& inst : objects_) {
    for (size_t j = 0; j < inst.joints.size(); ++j) {
      const JointDef& def = inst.model->joints[j];
      const bool slide = def.type == JointType::kSlide;
      const double rate = slide ? dJointGetSliderPositionRate(inst.joints[j])
                                : dJointGetHingeAngleRate(inst.joints[j]);
      const double fmax = def.damping * std::abs(rate);
      if (slide) {
        dJointSetSliderParam(inst.joints[j], dParamVel, 0);
        dJointSetSliderParam(inst.joints[j], dParamFMax, fmax);
      } else {
        dJointSetHingeParam(inst.joints[j], dParamVel, 0);
        dJointSetHingeParam(inst.joints[j], dParamFMax, fmax);
      }
    }
  }
  ClearContactFlags(false);
  CollideAll();
  UpdateGrasp();
  dRandSetSeed(static_cast<unsigned long>(step_count_) * 131u + 7u);  // see dRandInt above
  dWorldQuickStep(world_, config_.timestep);
  dJointGroupEmpty(contacts_);
  UpdateSleep();
  if (grasp_joint_) {
    const Vector3d f(grasp_feedback_.f1[0], grasp_feedback_.f1[1], grasp_feedback_.f1[2]);
    if (f.norm() > config_.grasp_break_force) Release();
  }
}

void World::UpdateSleep() {
  for (size_t i = kArmDof + 2; i < dynamic_bodies_.size(); ++i) {
    dBodyID body = dynamic_bodies_[i];
    if (!dBodyIsEnabled(body)) continue;  // ODE wakes a body when an awake one touches it
    const Eigen::Map<const Vector3d> v(dBodyGetLinearVel(body)), w(dBodyGetAngularVel(body));
    const bool still = v.norm() < kSleepLinear && w.norm() < kSleepAngular && body != grasp_body_;
    rest_count_[i] = still ? rest_count_[i] + 1 : 0;
    if (rest_count_[i] >= kSleepSubsteps) {
      dBodySetLinearVel(body, 0, 0, 0);
      dBodySetAngularVel(body, 0, 0, 0);
      dBodyDisable(body);
      rest_count_[i] = 0;
    }
  }
}

bool World::PhysicsHealthy() const {
  for (size_t b = 0; b < dynamic_bodies_.size(); ++b) {
    dBodyID body = dynamic_bodies_[b];
    const dReal* p = dBodyGetPosition(body);
    const dReal* v = dBodyGetLinearVel(body);
    const dReal* w = dBodyGetAngularVel(body);
    for (int i = 0; i < 3; ++i) {
      if (!std::isfinite(p[i]) || !std::isfinite(v[i]) || !std::isfinite(w[i])) return false;
      if (std::abs(p[i] - base_pos_[i]) > 4.0 || std::abs(v[i]) > 20 || std::abs(w[i]) > 300) {
        return false;
      }
    }
  }
  return true;
}

bool World::Step(const double action[7]) {
  EnsureOde();
  osc_.SetGoal(kin_, action);
  gripper_sign_ = action[6] > 0 ? 1.0 : action[6] < 0 ? -1.0 : 0.0;
  for (int s = 0; s < config_.substeps; ++s) {
    torque_fault_ = false;
    Substep();
    if (torque_fault_ || !PhysicsHealthy()) return false;
  }
  ++step_count_;
  ReadArm();
  return true;
}

// ---- state ----
// layout: step, gripper c (2), gripper sign, goal orientation (9), posture (7), grasp body index,
// grasp count, weld-time hand and object poses (14) and finger positions (2), then 15 values per
// dynamic body (pos,
// quat, linear and angular velocity, awake flag, rest counter).
namespace {
constexpr int kHeader = 1 + 2 + 1 + 9 + 7 + 2 + 14 + 2;
static_assert(kHeader == World::kStateHeader && kBodyStateSize == World::kBodyState);
}

int World::StateSize() const {
  return kHeader + kBodyStateSize * static_cast<int>(dynamic_bodies_.size());
}

void World::GetState(double* out) const {
  double* o = out;
  *o++ = step_count_;
  *o++ = gripper_state_[0];
  *o++ = gripper_state_[1];
  *o++ = gripper_sign_;
  const Matrix3d& ori = osc_.goal_ori();
  for (int i = 0; i < 9; ++i) *o++ = ori(i / 3, i % 3);
  for (int i = 0; i < kArmDof; ++i) *o++ = osc_.posture()[i];
  const auto it = std::find(dynamic_bodies_.begin(), dynamic_bodies_.end(), grasp_body_);
  *o++ = grasp_body_ ? static_cast<double>(it - dynamic_bodies_.begin()) : -1.0;
  *o++ = grasp_count_;
  std::memcpy(o, grasp_attach_poses_, sizeof(grasp_attach_poses_));
  o += 14;
  *o++ = weld_fingers_[0];
  *o++ = weld_fingers_[1];
  for (size_t b = 0; b < dynamic_bodies_.size(); ++b) {
    dBodyID body = dynamic_bodies_[b];
    const dReal* p = dBodyGetPosition(body);
    const dReal* q = dBodyGetQuaternion(body);
    const dReal* v = dBodyGetLinearVel(body);
    const dReal* w = dBodyGetAngularVel(body);
    for (int i = 0; i < 3; ++i) *o++ = p[i];
    for (int i = 0; i < 4; ++i) *o++ = q[i];
    for (int i = 0; i < 3; ++i) *o++ = v[i];
    for (int i = 0; i < 3; ++i) *o++ = w[i];
    *o++ = dBodyIsEnabled(body) ? 1.0 : 0.0;
    *o++ = rest_count_[b];
  }
}

void World::ValidateState(const double* in) const {
  auto fail = [](const std::string& what) {
    throw std::invalid_argument("invalid world state: " + what);
  };
  auto integral = [](double v, double lo, double hi) {
    return std::isfinite(v) && v == std::floor(v) && v >= lo && v <= hi;
  };
  const int bodies = static_cast<int>(dynamic_bodies_.size());
  for (int i = 0; i < StateSize(); ++i) {
    if (!std::isfinite(in[i])) fail("entry " + std::to_string(i) + " is not finite");
  }
  if (!integral(in[0], 0, 1e9)) fail("the step counter (entry 0) must be a whole number >= 0");
  const int grasp_entry = kHeader - 18;  // after step, gripper (3), goal (9), posture (7)
  const double grasp = in[grasp_entry], count = in[grasp_entry + 1];
  if (!(grasp == -1 || integral(grasp, kArmDof + 2, bodies - 1))) {
    fail("the grasped body (entry " + std::to_string(grasp_entry) + ") must be -1 or an object "
         "body index in [" + std::to_string(kArmDof + 2) + ", " + std::to_string(bodies - 1) + "]");
  }
  if (!integral(count, 0, 1e9)) fail("the grasp counter must be a whole number >= 0");
  for (int b = 0; b < bodies; ++b) {
    const double* v = in + kHeader + kBodyStateSize * b;
    const double qn = std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
    const std::string body = "body " + std::to_string(b);
    if (std::abs(qn - 1) > 1e-6) fail(body + ": quaternion norm " + std::to_string(qn) + " is not 1");
    for (int i = 7; i < 10; ++i) {
      if (std::abs(v[i]) > 20) fail(body + ": linear velocity over 20 m/s");
      if (std::abs(v[i + 3]) > 300) fail(body + ": angular velocity over 300 rad/s");
    }
    if (v[13] != 0 && v[13] != 1) fail(body + ": the awake flag must be 0 or 1");
    if (!integral(v[14], 0, 1e9)) fail(body + ": the rest counter must be a whole number >= 0");
  }
}

void World::SetState(const double* in) {
  ValidateState(in);
  const double* s = in;
  step_count_ = static_cast<int>(*s++);
  gripper_state_[0] = *s++;
  gripper_state_[1] = *s++;
  gripper_sign_ = *s++;
  Matrix3d ori;
  for (int i = 0; i < 9; ++i) ori(i / 3, i % 3) = *s++;
  Vector7d posture;
  for (int i = 0; i < kArmDof; ++i) posture[i] = *s++;
  const int grasp_index = static_cast<int>(*s++);
  const int grasp_count = static_cast<int>(*s++);
  double attach[14];
  std::memcpy(attach, s, sizeof(attach));
  s += 14;
  const double weld_fingers[2] = {s[0], s[1]};
  s += 2;
  Release();
  // kept even without a grasp, so GetState gives back exactly what was set (no stale poses from
  // an earlier episode's weld)
  std::memcpy(grasp_attach_poses_, attach, sizeof(attach));
  auto set_body = [](dBodyID body, const double* v) {
    dBodySetPosition(body, v[0], v[1], v[2]);
    dQuaternion q = {v[3], v[4], v[5], v[6]};
    dBodySetQuaternion(body, q);
    // dBodySetQuaternion renormalizes, which is not idempotent in floating point: put the saved
    // bits back (ODE hands out pointers to the body's own q and R) so a round trip is exact
    std::memcpy(const_cast<dReal*>(dBodyGetQuaternion(body)), q, sizeof(q));
    dQtoR(q, const_cast<dReal*>(dBodyGetRotation(body)));
  };
  if (grasp_index >= 0) {
    // re-weld from the poses it was welded at, so the joint holds the same relative offset
    dBodyID body = dynamic_bodies_.at(grasp_index);
    set_body(links_.back(), attach);
    set_body(body, attach + 7);
    int object = -1;
    for (int i = 0; i < num_objects() && object < 0; ++i) {
      for (dBodyID b : objects_[i].bodies) object = b == body ? i : object;
    }
    Attach(body, object);
  }
  std::copy(weld_fingers, weld_fingers + 2, weld_fingers_);
  grasp_count_ = grasp_count;
  for (size_t i = 0; i < dynamic_bodies_.size(); ++i) {
    dBodyID body = dynamic_bodies_[i];
    set_body(body, s);
    dBodySetLinearVel(body, s[7], s[8], s[9]);
    dBodySetAngularVel(body, s[10], s[11], s[12]);
    if (s[13] != 0) {
      dBodyEnable(body);
    } else {
      dBodyDisable(body);
    }
    rest_count_[i] = static_cast<int>(s[14]);
    s += kBodyStateSize;
  }
  ReadArm();
  osc_.SetGoalState(kin_.grip.translation(), ori, posture);
  RefreshContacts();
}

void World::ClearContactFlags(bool all) {
  // sleeping objects do not move, so flags between two of them (or one and the scenery) stay
  // valid: only pairs with an awake side are recomputed
  std::vector<char>& awake = owner_awake_;
  awake.assign(contact_stride_, 0);
  awake[ContactSlot(kRobot)] = 1;
  for (int i = 0; i < num_objects(); ++i) {
    for (dBodyID b : objects_[i].bodies) awake[ContactSlot(i)] |= b && dBodyIsEnabled(b);
  }
  for (int a = 0; a < contact_stride_; ++a) {
    for (int b = 0; b < contact_stride_; ++b) {
      if (all || awake[a] || awake[b]) contact_[a * contact_stride_ + b] = 0;
    }
  }
  pad_touch_[0] = pad_touch_[1] = -1;
  pad_body_[0] = pad_body_[1] = nullptr;
}

void World::RefreshContacts() {
  ClearContactFlags(true);
  collide_sleeping_ = true;  // after a state load, rebuild every flag
  CollideAll();
  collide_sleeping_ = false;
  dJointGroupEmpty(contacts_);
}

}  // namespace hiroc::sim
