#include "cpp/expert/expert.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "cpp/expert/ik.h"

namespace hiroc::expert {
namespace {

using Eigen::AngleAxisd;
using Eigen::Isometry3d;
using Eigen::Matrix3d;
using Eigen::Vector3d;
using tasks::SubgoalKind;

constexpr double kPreGrasp = 0.10;  // m above a grasp before descending
// the least carry height over the table: clears the cabinet (0.22), basket rim (0.15), stove
constexpr double kCarryHeight = 0.22;
// how far past a sideways region's near face an inserted object's origin goes at least
constexpr double kMinInsert = 0.02;
// ... and how it searches for the deepest: from kBackMargin short of the back face, in steps of
// kInsertStep, until the hand clears the opening by kHandClearance
constexpr double kBackMargin = 0.02;
constexpr double kInsertStep = 0.005;
constexpr double kHandClearance = 0.004;
// a waypoint is given up once the hand has moved less than kStillMove (m) and turned less than
// kStillTurn (rad) in kStillSteps steps; the turn counts so a knob twist in place is not "still"
constexpr double kStillMove = 0.002;
constexpr double kStillTurn = 0.02;
constexpr int kStillSteps = 15;
// ... and the waypoints a blocked hand gains nothing by pressing on (the way down onto a grasp,
// the carry to above a target), sooner: once it has come no nearer by kStillMove in
// kBlockedSteps (nearer, not moved: a blocked hand slides along what blocks it). While the
// hand is blocked, its frames all look alike and what ends them (a step count) is not in them, so
// a policy that imitates the demo cannot tell when to move on, and under greedy decoding it stays
// there for good.
constexpr int kBlockedSteps = 4;
constexpr int kGraspRetries = 2;  // approaches again after a lift that holds nothing
// how clear of everything but its container an object set into a region must come down (m)
constexpr double kPlaceClearance = 0.004;
// the turn command's cap on each axis, the turn's axis kept (action units; OSC_POSE turns the goal
// 0.5 rad a unit). Commanded at up to 1.0, a big turn (back off a drawer's handle, round a bottle)
// took a few steps far beyond the q99 of a suite's other turns, and the bounds_q99 normalization
// of the policy's targets cut 16-22% of goal 2, 3 and 9's commanded turning (capped: 0-7%).
constexpr double kMaxTurn = 0.5;

Matrix3d Frame(const Vector3d& x, const Vector3d& z) {
  Matrix3d r;
  r.col(0) = x.normalized();
  r.col(2) = z.normalized();
  r.col(1) = r.col(2).cross(r.col(0));
  return r;
}

double Angle(const Matrix3d& a, const Matrix3d& b) { return AngleAxisd(a * b.transpose()).angle(); }

bool IsBowlLike(const std::string& category) {
  return category == "akita_black_bowl" || category == "glazed_rim_porcelain_ramekin";
}

}  // namespace

ScriptedExpert::ScriptedExpert(tasks::TaskEnv* env, const ExpertConfig& config)
    : env_(env), config_(config), rng_(config.seed) {}

void ScriptedExpert::Reset() {
  rng_.seed(config_.seed);  // every episode draws the same noise for one seed, in any order
  queue_.clear();
  subgoal_ = -1;
  steps_ = 0;
  still_steps_ = -1;
  blocked_steps_ = -1;
  replan_ = false;
  failed_grasps_.clear();
}

void ScriptedExpert::Add(const Vector3d& pos, const Matrix3d& rot, double gripper, double tol,
                         int max_steps) {
  Waypoint w;
  w.pos = pos;
  w.rot = rot;
  w.gripper = gripper;
  w.tol = tol;
  w.max_steps = max_steps;
  queue_.push_back(w);
}

void ScriptedExpert::Close(const Vector3d& pos, const Matrix3d& rot) {
  // hold still and close until the grasp assist holds something (at most a second)
  Add(pos, rot, 1, 1.0, 20);
  queue_.back().min_steps = 4;
  queue_.back().until_grasped = true;
}

void ScriptedExpert::Open(const Vector3d& pos, const Matrix3d& rot) {
  Add(pos, rot, -1, 1.0, 6);  // the fingers need 6 steps to let go
  queue_.back().min_steps = 6;
}

Matrix3d ScriptedExpert::TopDown(Vector3d closing, const Matrix3d& from) const {
  closing.z() = 0;
  const Vector3d down(0, 0, -1);
  const Matrix3d a = Frame(closing, down), b = Frame(-closing, down);
  return Angle(a, from) <= Angle(b, from) ? a : b;
}

bool ScriptedExpert::Reachable(const Vector3d& pos, const Matrix3d& rot) const {
  IkRequest req;
  req.base = Isometry3d(Eigen::Translation3d(env_->world().robot_base()));
  req.target_pos = pos;
  req.target_rot = rot;
  req.seed = env_->world().arm_q();
  req.floor_z = env_->table_z();
  return SolveIk(req).ok;
}

namespace {

// An oriented box: centre, axes (columns), half sizes.
struct Obb {
  Vector3d c;
  Matrix3d r;
  Vector3d h;
};

// Separating-axis gap between two boxes (face and edge axes): positive = apart by at least that
// much, negative = overlapping.
double ObbGap(const Obb& a, const Obb& b) {
  Vector3d axes[15];
  int n = 0;
  for (int i = 0; i < 3; ++i) axes[n++] = a.r.col(i);
  for (int i = 0; i < 3; ++i) axes[n++] = b.r.col(i);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      const Vector3d e = a.r.col(i).cross(b.r.col(j));
      if (e.squaredNorm() > 1e-10) axes[n++] = e.normalized();
    }
  }
  const Vector3d d = b.c - a.c;
  double gap = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < n; ++k) {
    const Vector3d& u = axes[k];
    const double ra = (a.r.transpose() * u).cwiseAbs().dot(a.h);
    const double rb = (b.r.transpose() * u).cwiseAbs().dot(b.h);
    gap = std::max(gap, std::abs(d.dot(u)) - ra - rb);
  }
  return gap;
}

// The shapes of object `o` as boxes (capsules and spheres by their bounds), but the parts
// `skip(o, part)` names.
template <typename Skip>
void AddObjectBoxes(const sim::World& w, int o, const Skip& skip, std::vector<Obb>* boxes) {
  const sim::ObjectInstance& inst = w.object(o);
  for (size_t part = 0; part < inst.model->parts.size(); ++part) {
    if (skip(o, static_cast<int>(part))) continue;
    const Isometry3d pose = w.PartPose(o, static_cast<int>(part));
    for (const sim::Shape& s : inst.model->parts[part].shapes) {
      Obb box{pose * s.pos, pose.linear() * s.rot.toRotationMatrix(), s.size};
      if (s.type == sim::ShapeType::kCapsule)
        box.h = {s.size.x(), s.size.x(), s.size.x() + s.size.y()};
      if (s.type == sim::ShapeType::kSphere) box.h = Vector3d::Constant(s.size.x());
      boxes->push_back(box);
    }
  }
}

// Every object's boxes but the parts `skip(object, part)` names.
template <typename Skip>
std::vector<Obb> SceneBoxes(const sim::World& w, const Skip& skip) {
  std::vector<Obb> boxes;
  for (int o = 0; o < w.num_objects(); ++o) AddObjectBoxes(w, o, skip, &boxes);
  return boxes;
}

// The scene without object `ignore`.
std::vector<Obb> SceneWithout(const sim::World& w, int ignore) {
  return SceneBoxes(w, [ignore](int o, int) { return o == ignore; });
}

// The gripper as boxes in the grip-site frame (x: closing axis, z: toward the fingertips): the
// open fingers, the hand, and the flange and wrist above it.
// The fingers' half span along x is the caller's: 0.06 open, less when closed on something.
constexpr struct {
  double cz, hx, hy, hz;
} kGripperBoxes[] = {
    {-0.0175, 0.0, 0.012, 0.0215}, {-0.067, 0.105, 0.035, 0.028}, {-0.16, 0.05, 0.05, 0.065}};

// Least gap between the boxes `held` and those of `scene` as `held` moves in a straight line from
// `from` to `to` (shifts from where it is), checked every 2 cm or less; negative when they would
// collide.
double SweptClearance(const std::vector<Obb>& scene, const std::vector<Obb>& held,
                      const Vector3d& from, const Vector3d& to) {
  const int n = std::max(1, static_cast<int>(std::ceil((to - from).norm() / 0.02)));
  double clear = std::numeric_limits<double>::infinity();
  for (int k = 0; k <= n; ++k) {
    const Vector3d at = from + (to - from) * (static_cast<double>(k) / n);
    for (Obb b : held) {
      b.c += at;
      for (const Obb& s : scene) clear = std::min(clear, ObbGap(b, s));
    }
  }
  return clear;
}

// Where the lift after a grasp with `rot` first backs the hand out: along its axis (further
// for a tilted grasp), then it rises.
Vector3d LiftBackOut(const Matrix3d& rot) {
  const bool tilted = rot.col(2).z() > -0.99;
  return -(tilted ? 1.5 : 1.0) * kPreGrasp * rot.col(2);
}

// Least gap between the gripper (posed at `grip` with `rot`, fingers spanning ±finger_span along
// the closing axis) and the boxes of `scene` or the table at `table_z`, at five poses along the
// straight approach from `from`; negative when they would collide.
double GripperClearance(const std::vector<Obb>& scene, double table_z, const Vector3d& grip,
                        const Matrix3d& rot, const Vector3d& from, double finger_span) {
  double clear = std::numeric_limits<double>::infinity();
  for (int k = 0; k <= 4; ++k) {
    const Vector3d at = from + (grip - from) * (k / 4.0);
    for (const auto& g : kGripperBoxes) {
      const Obb box{
          at + rot * Vector3d(0, 0, g.cz), rot, {g.hx > 0 ? g.hx : finger_span, g.hy, g.hz}};
      for (const Obb& s : scene) clear = std::min(clear, ObbGap(box, s));
      // and the table (or floor) under everything
      const double lowest =
          box.c.z() - (box.r.transpose() * Vector3d::UnitZ()).cwiseAbs().dot(box.h);
      clear = std::min(clear, lowest - table_z + 0.005);
    }
  }
  return clear;
}

}  // namespace

Vector3d ScriptedExpert::Entry(const std::string& target) const {
  // a region under a roof (the microwave's cavity) is entered sideways through its open front
  const std::string suffix = "heating_region";
  if (target.size() < suffix.size() ||
      target.compare(target.size() - suffix.size(), suffix.size(), suffix) != 0) {
    return Vector3d::Zero();
  }
  const tasks::SiteRef& site = env_->Site(target);
  return env_->world().PartPose(site.object, 0).linear() * Vector3d::UnitY();
}

Vector3d ScriptedExpert::Inserted(const tasks::Subgoal& place, const Vector3d& offset, double lift,
                                  double depth) const {
  Vector3d center;
  double surface;
  TargetSurface(place, &center, &surface);
  const double half = env_->Site(place.target).half.y();  // Entry() is the site's y axis
  Vector3d grip = center + (depth - half) * Entry(place.target) - offset;
  grip.z() = surface + 0.012 + lift;
  return grip;
}

void ScriptedExpert::TargetSurface(const tasks::Subgoal& g, Vector3d* center, double* surface,
                                   bool* covered) const {
  if (covered) *covered = false;
  const sim::World& w = env_->world();
  const int target = w.FindObject(g.target);
  if (target >= 0) {
    const Isometry3d pose = w.ObjectPose(target);
    const sim::ObjectModel& m = *w.object(target).model;
    *center = pose.translation();
    *surface = pose.translation().z() + (IsBowlLike(m.category) ? 0.012 : m.top_z);
    return;
  }
  const tasks::SiteRef& site = env_->Site(g.target);
  const Isometry3d pose = env_->SitePose(site);
  *center = pose.translation();
  // several objects bound for one region share it side by side along its longer axis
  bool in = false;
  int count = 0, index = 0;
  for (const tasks::Predicate& p : env_->spec().problem.goal) {
    if (p.args.size() != 2 || p.args[1] != g.target) continue;
    if (p.args[0] == g.object) {
      in = p.op == "in";
      index = count;
    }
    ++count;
  }
  if (count > 1) {
    // in a container, along its longer side (the walls keep them apart); on a surface, along
    // the diagonal, 9.5 cm apart where it fits (two moka pots on one burner)
    Vector3d dir = Vector3d::Zero();
    double spacing;
    if (in) {
      const int axis = site.half.x() >= site.half.y() ? 0 : 1;
      dir[axis] = 1;
      spacing = std::min(2 * site.half[axis] / count, 0.09);
    } else {
      dir = Vector3d(site.half.x(), site.half.y(), 0).normalized();
      spacing = std::min(2 * site.half.head<2>().norm() / count, 0.095);
    }
    *center += pose.linear() * dir * spacing * (index - 0.5 * (count - 1));
  }
  *surface =
      in ? pose.translation().z() - site.half.z() + 0.005 : pose.translation().z() + site.half.z();
  // into a region partly covered from above (a drawer under the one over it), not entered
  // sideways: the clearest spot on a 1 cm grid when the centre is covered
  if (!in || count > 1 || Entry(g.target).squaredNorm() > 0) return;
  const int object = env_->ObjectIndex(g.object);
  const std::vector<Obb> scene = SceneWithout(w, object);
  std::vector<Obb> held;
  AddObjectBoxes(w, object, [](int, int) { return false; }, &held);
  const Vector3d now = w.ObjectPose(object).translation();
  const double lift = w.object(object).model->bottom_z;
  auto clearance = [&](const std::vector<Obb>& boxes, const Vector3d& c) {
    const Vector3d shift = Vector3d(c.x(), c.y(), *surface + 0.015 - lift) - now;
    return SweptClearance(boxes, held, shift + Vector3d(0, 0, 0.2), shift);
  };
  // covered: something other than the container's own walls is in the way at the centre
  const std::vector<Obb> others = SceneBoxes(
      w, [&](int o, int p) { return o == object || (o == site.object && p == site.part); });
  if (clearance(others, *center) >= kPlaceClearance) return;
  if (covered) *covered = true;
  double best = clearance(scene, *center);
  const Vector3d middle = *center;
  for (double x = 0.01 - site.half.x(); x < site.half.x() - 0.005; x += 0.01) {
    for (double y = 0.01 - site.half.y(); y < site.half.y() - 0.005; y += 0.01) {
      const Vector3d c = middle + pose.linear() * Vector3d(x, y, 0);
      const double clear = clearance(scene, c);
      if (clear > best + 1e-4) {
        best = clear;
        *center = c;
      }
    }
  }
}

// ---- subgoal primitives ----

void ScriptedExpert::PlanApproach(const tasks::Subgoal& g) {
  const sim::World& w = env_->world();
  const int object = w.FindObject(g.object);
  if (object < 0 || !w.object(object).model->joints.empty()) {
    PlanArticulation(g);
    return;
  }
  const Isometry3d pose = w.ObjectPose(object);
  const sim::ObjectModel& m = *w.object(object).model;
  if (m.grasps.empty()) throw std::logic_error(m.category + " has no grasp");
  // best grasp: reachable, the hand's footprint clear of its neighbours, least rotation; for a
  // sideways insertion, the grasp at the back of the object so it goes in ahead of the hand
  Vector3d entry = Vector3d::Zero();
  const tasks::Subgoal* place = nullptr;
  for (const tasks::Subgoal& later : env_->spec().subgoals) {
    if (later.kind == SubgoalKind::kPlace && later.object == g.object) {
      entry = Entry(later.target);
      place = &later;
    }
  }
  if (place && MakeRoom(*place)) return;
  // where the grip site will be when the object is set down, for a grasp at `p`
  Vector3d place_center = Vector3d::Zero();
  double place_surface = 0;
  // (into an open container the object is let go above the floor from over the rim: nothing
  // to check there, unless the region is covered from above)
  bool check_place = false;
  if (place) {
    TargetSurface(*place, &place_center, &place_surface, &check_place);
    for (const tasks::Predicate& q : env_->spec().problem.goal) {
      if (q.args.size() == 2 && q.args[0] == place->object && q.args[1] == place->target) {
        check_place = check_place || q.op == "on";
      }
    }
  }
  const double bottom = pose.translation().z() + m.bottom_z;
  auto place_grip = [&](const Vector3d& p) {
    const Vector3d offset = p - pose.translation();
    return Vector3d(place_center.x() + offset.x(), place_center.y() + offset.y(),
                    place_surface + 0.015 + (p.z() - bottom));
  };
  const Matrix3d now = w.EefRot();
  const std::vector<Obb> scene = SceneWithout(w, object);
  std::vector<Obb> held, near;  // the object, and what is within 0.4 m of it
  AddObjectBoxes(w, object, [](int, int) { return false; }, &held);
  for (const Obb& b : scene) {
    if ((b.c - pose.translation()).norm() < 0.4 + b.h.norm()) near.push_back(b);
  }
  const double table_z = env_->table_z();
  double best = std::numeric_limits<double>::infinity();
  Vector3d point = pose.translation();
  Matrix3d rot = now;
  for (const sim::Grasp& gr : m.grasps) {
    const Vector3d p = pose * gr.point;
    const Vector3d axis = gr.yaw_free ? now.col(0) : Vector3d(pose.linear() * gr.closing_axis);
    // a closing axis turned by θ spans width / cos θ: turn it where that still fits
    std::vector<double> turns;
    const int n = gr.yaw_free ? 12 : 7;
    for (int k = 0; k < n; ++k) {
      const double t = gr.yaw_free ? k * M_PI / n : (k - 3) * M_PI / 12;
      if (gr.width / std::cos(t) < 0.07) turns.push_back(t);
    }
    for (double t : turns) {
      const Matrix3d level = TopDown(AngleAxisd(t, Vector3d::UnitZ()) * axis, now);
      // straight down, or leaning up to 45° to move the hand away from clutter: about the
      // gripper's y (along the jaw) or about the closing axis (across it; the pads still face
      // each other horizontally)
      for (int lean = 0; lean < 9; ++lean) {
        const double tilt =
            lean == 0 ? 0.0 : ((lean - 1) % 4 < 2 ? 0.4 : 0.8) * (lean % 2 ? 1 : -1);
        const Vector3d about = lean <= 4 ? Vector3d::UnitY() : Vector3d::UnitX();
        const Matrix3d r = level * AngleAxisd(tilt, about).toRotationMatrix();
        const Vector3d pre = p - kPreGrasp * r.col(2);
        double clear = GripperClearance(scene, table_z, p, r, pre, 0.06);
        const double closed = 0.5 * gr.width / std::cos(t) + 0.011;
        if (check_place && entry.squaredNorm() == 0) {  // and where it will set the object down
          const Vector3d down = place_grip(p);
          clear = std::min(
              clear, GripperClearance(scene, table_z, down, r, down + Vector3d(0, 0, 0.1), closed));
        }
        if (entry.squaredNorm() > 0) {  // the hand stays outside the opening it pushes into
          const Vector3d in = Inserted(*place, pose.translation() - p, p.z() - bottom, kMinInsert);
          clear =
              std::min(clear, GripperClearance(scene, table_z, in, r, in - 0.15 * entry, closed));
        }
        double cost = Angle(r, now) * 0.3 + 1.5 * std::abs(tilt) +
                      (p - w.EefPos()).head<2>().norm() + 50 * std::max(0.0, 0.015 - clear) +
                      20 * (p - pose.translation()).dot(entry);
        for (const auto& [fp, fr] : failed_grasps_) {
          if ((fp - p).norm() < 0.02 && Angle(fr, r) < 0.3) cost += 10;
        }
        if (cost >= best) continue;
        // and the object on its way out: backed out with the hand, then up (the first
        // centimetre left out, where it leaves what it stands on)
        const Vector3d back = LiftBackOut(r);
        const double lifted =
            std::min(SweptClearance(near, held, 0.01 * back.normalized(), back),
                     SweptClearance(near, held, back, back + Vector3d(0, 0, 0.1)));
        cost +=
            50 * (std::max(0.0, 0.015 - std::min(clear, lifted)) - std::max(0.0, 0.015 - clear));
        if (cost >= best) continue;
        const bool ok = Reachable(p, r) && Reachable(pre, r);
        const double total = cost + (ok ? 0 : 100);
        if (total < best) {
          best = total;
          point = p;
          rot = r;
          held_span_ = closed;
          last_grasp_ = {p, r};
        }
      }
    }
  }
  // an unreachable best grasp is still tried: the OSC gets as close as it can
  if (!std::isfinite(best)) throw std::logic_error(m.category + ": no grasp fits the gripper");
  // travel above everything movable, then come in along the gripper's axis
  double travel = w.EefPos().z();
  for (int o = 0; o < w.num_objects(); ++o) {
    if (o == object || w.object(o).model->fixture) continue;
    travel = std::max(travel, w.ObjectPose(o).translation().z() + w.object(o).model->top_z + 0.06);
  }
  const Vector3d above = point - kPreGrasp * rot.col(2);
  travel = std::max(travel, above.z());
  Add(Vector3d(w.EefPos().x(), w.EefPos().y(), travel), now, -1, 0.03, 25);
  Add(Vector3d(above.x(), above.y(), travel), rot, -1, 0.015);
  // down to the pre-grasp point, which can lie where a fixture's top stops the fingers (a
  // bowl beside the stove): the descent from there slides them off it
  Add(above, rot, -1, 0.01);
  queue_.back().ends_when_blocked = true;
  Add(point, rot, -1, 0.006, 40);
  queue_.back().speed = 0.6;
  queue_.back().ends_when_blocked = true;
}

bool ScriptedExpert::MakeRoom(const tasks::Subgoal& place) {
  // a drawer not out to its limit leaves too little room in front of the drawer above (LIBERO's
  // init states open them 0.14-0.16): push it out by its front wall's inside, fingers closed
  const sim::World& w = env_->world();
  if (w.FindObject(place.target) >= 0) return false;
  const tasks::SiteRef& site = env_->Site(place.target);
  if (site.object < 0) return false;
  const sim::ObjectInstance& inst = w.object(site.object);
  for (size_t k = 0; k < inst.model->joints.size(); ++k) {
    const sim::JointDef& j = inst.model->joints[k];
    if (j.part != site.part || j.type != sim::JointType::kSlide) continue;
    const double q = w.JointPosition(site.object, static_cast<int>(k));
    if (q - j.lower < 0.005 || q > j.open_below) return false;
    const Isometry3d pose = env_->SitePose(site);
    const Vector3d out = -(inst.base_pose.linear() * j.axis);
    const Vector3d bar = inst.base_pose.linear() * Vector3d::UnitX();
    // 2 cm inside the front wall, fingertips 2.5 cm over the floor
    const Vector3d at =
        pose.translation() + (site.half.y() - 0.02) * out + Vector3d(0, 0, 0.025 - site.half.z());
    const Matrix3d rot = TopDown(bar, w.EefRot());
    const double travel = std::max(w.EefPos().z(), at.z() + 0.15);
    Add(Vector3d(w.EefPos().x(), w.EefPos().y(), travel), w.EefRot(), 1, 0.03, 25);
    Add(Vector3d(at.x(), at.y(), travel), rot, 1, 0.015);
    Add(at, rot, 1, 0.008, 40);
    queue_.back().speed = 0.5;
    // past the limit, which stops the drawer (and then the hand: the waypoint is given up)
    Add(at + (q - j.lower + 0.02) * out, rot, 1, 0.002, 40);
    queue_.back().speed = 0.4;
    Add(at + (q - j.lower) * out + Vector3d(0, 0, 0.15), rot, -1, 0.02, 30);
    replan_ = true;
    return true;
  }
  return false;
}

void ScriptedExpert::PlanLift() {
  const sim::World& w = env_->world();
  Close(w.EefPos(), w.EefRot());
  // back out the way the gripper came in (straight up for a vertical grasp), then rise
  const bool tilted = w.EefRot().col(2).z() > -0.99;
  const Vector3d back = w.EefPos() + LiftBackOut(w.EefRot());
  const double z = std::max(back.z() + 0.04, env_->table_z() + kCarryHeight);
  if (tilted) Add(back, w.EefRot(), 1, 0.015, 30);
  Add(Vector3d(back.x(), back.y(), z), w.EefRot(), 1, 0.02, 40);
}

void ScriptedExpert::PlanMoveTo(const tasks::Subgoal& g) {
  const sim::World& w = env_->world();
  const int object = env_->ObjectIndex(g.object);
  Vector3d center;
  double surface;
  TargetSurface(g, &center, &surface);
  // carry the object's underside 4 cm over the target's top (a basket rim, a cabinet)
  int owner = w.FindObject(g.target);
  if (owner < 0) owner = env_->Site(g.target).object;
  double top = surface;
  if (owner >= 0)
    top = std::max(top, w.ObjectPose(owner).translation().z() + w.object(owner).model->top_z);
  const Isometry3d pose = w.ObjectPose(object);
  const double hang = w.EefPos().z() - (pose.translation().z() + w.object(object).model->bottom_z);
  const double z = std::max({w.EefPos().z(), env_->table_z() + kCarryHeight, top + 0.04 + hang});
  const Vector3d offset = pose.translation() - w.EefPos();
  Add(Vector3d(w.EefPos().x(), w.EefPos().y(), z), w.EefRot(), 1, 0.02, 30);
  const Vector3d entry = Entry(g.target);
  if (entry.squaredNorm() > 0) {
    // line up in front of the opening with the object's underside just above the floor
    const Vector3d front = center - 0.2 * entry - offset;
    const double low = surface + 0.012 -
                       (pose.translation().z() + w.object(object).model->bottom_z) + w.EefPos().z();
    Add(Vector3d(front.x(), front.y(), z), w.EefRot(), 1, 0.015, 80);
    Add(Vector3d(front.x(), front.y(), low), w.EefRot(), 1, 0.008, 60);
    queue_.back().speed = 0.6;
    return;
  }
  // a target beyond the arm's reach (Spatial 6's far plate, the elbow at its limit) stops the
  // hand short of it: the object is set down from there
  Add(Vector3d(center.x() - offset.x(), center.y() - offset.y(), z), w.EefRot(), 1, 0.01, 80);
  queue_.back().ends_when_blocked = true;
}

void ScriptedExpert::PlanPlace(const tasks::Subgoal& g) {
  const sim::World& w = env_->world();
  const int object = env_->ObjectIndex(g.object);
  Vector3d center;
  double surface;
  TargetSurface(g, &center, &surface);
  const Isometry3d pose = w.ObjectPose(object);
  const double bottom = pose.translation().z() + w.object(object).model->bottom_z;
  const double lower = surface + 0.015 - bottom;  // eef displacement that puts it 1.5 cm above
  const Vector3d offset = pose.translation() - w.EefPos();
  const Vector3d entry = Entry(g.target);
  if (entry.squaredNorm() > 0) {
    // slide in as deep as the hand stays outside the opening, set down, back out
    const std::vector<Obb> scene = SceneWithout(w, object);
    const double lift = w.EefPos().z() - bottom;
    const double half = env_->Site(g.target).half.y();
    Vector3d in = Inserted(g, offset, lift, kMinInsert);
    for (double depth = half - kBackMargin; depth > kMinInsert; depth -= kInsertStep) {
      const Vector3d p = Inserted(g, offset, lift, depth);
      if (GripperClearance(scene, env_->table_z(), p, w.EefRot(), p - 0.15 * entry, held_span_) >
          kHandClearance) {
        in = p;
        break;
      }
    }
    Add(Vector3d(in.x(), in.y(), w.EefPos().z()), w.EefRot(), 1, 0.008, 60);
    queue_.back().speed = 0.5;
    const Vector3d at = queue_.back().pos;
    Open(at, w.EefRot());
    Add(at - 0.18 * entry, w.EefRot(), -1, 0.015, 40);
    Add(at - 0.18 * entry + Vector3d(0, 0, 0.12), w.EefRot(), -1, 0.02, 30);
    return;
  }
  Vector3d down(center.x() - offset.x(), center.y() - offset.y(), w.EefPos().z() + lower);
  Add(down, w.EefRot(), 1, 0.008, 50);
  queue_.back().speed = 0.5;
  Open(down, w.EefRot());
  Add(down + Vector3d(0, 0, 0.10), w.EefRot(), -1, 0.02, 30);
}

void ScriptedExpert::PlanPush(const tasks::Subgoal& g) {
  // slide the object along the table to the target with a rim grasp: two axis-aligned legs, in
  // the order whose swept path stays clear of the other objects
  const sim::World& w = env_->world();
  const int object = env_->ObjectIndex(g.object);
  const Vector3d target = env_->SitePose(env_->Site(g.target)).translation();
  const Vector3d start = w.ObjectPose(object).translation();
  const double radius = 0.069;  // the plate's rim
  std::array<Vector3d, 2> best_path{target, target};
  double best_clear = -std::numeric_limits<double>::infinity();
  for (int first : {1, 0}) {
    Vector3d corner = start;
    corner[first] = target[first];
    double clear = std::numeric_limits<double>::infinity();
    for (int k = 0; k <= 20; ++k) {
      const double t = k / 20.0;
      const Vector3d p = t < 0.5 ? Vector3d(start + 2 * t * (corner - start))
                                 : Vector3d(corner + (2 * t - 1) * (target - corner));
      for (int o = 0; o < w.num_objects(); ++o) {
        if (o == object) continue;
        const sim::ObjectModel& m = *w.object(o).model;
        for (size_t part = 0; part < m.parts.size(); ++part) {
          const Isometry3d pose = w.PartPose(o, static_cast<int>(part));
          for (const sim::Shape& sh : m.parts[part].shapes) {
            const Vector3d c = pose * sh.pos;
            clear = std::min(clear, (c - p).head<2>().norm() - sim::PlanRadius(sh) - radius);
          }
        }
      }
    }
    if (clear > best_clear) {
      best_clear = clear;
      best_path = {corner, target};
    }
  }
  Close(w.EefPos(), w.EefRot());
  const Vector3d offset = w.EefPos() - start;
  const Vector3d lift(0, 0, 0.008);  // just clear of the table: friction would break the grasp
  for (const Vector3d& p : best_path) {
    Add(Vector3d(p.x(), p.y(), start.z()) + offset + lift, w.EefRot(), 1, 0.008, 80);
    queue_.back().speed = 0.5;
  }
  const Vector3d at = queue_.back().pos;
  Open(at, w.EefRot());
  Add(at + Vector3d(0, 0, 0.1), w.EefRot(), -1, 0.02, 30);
}

void ScriptedExpert::PlanArticulation(const tasks::Subgoal& g) {
  sim::World& w = env_->world();
  const auto [object, joint] = env_->Articulation(g.object);
  const sim::ObjectInstance& inst = w.object(object);
  const sim::JointDef& j = inst.model->joints[joint];
  const Isometry3d part = w.PartPose(object, j.part);
  const sim::Site* handle = inst.model->FindSite("handle_" + j.name);
  const Vector3d h = part * (handle ? handle->center : Vector3d::Zero());
  const Matrix3d now = w.EefRot();
  const bool approach = g.kind == SubgoalKind::kApproach;

  if (j.type == sim::JointType::kSlide) {
    // drawers open toward -axis. The hand faces the handle block level, or pitched down as far
    // as 45° where its long side would meet the table, the drawer above or what stands in front
    // (`clearance(dir, rot)`). Pinching, the fingers close across the block; pushing, closed,
    // they may also lie along it.
    const Vector3d out = -(inst.base_pose.linear() * j.axis);
    const Vector3d bar = inst.base_pose.linear() * Vector3d::UnitX();
    const double table_z = env_->table_z();
    auto facing = [&](bool push, auto clearance) {
      std::pair<Vector3d, Matrix3d> best_pose{-out, now};
      double best = -std::numeric_limits<double>::infinity();
      for (double pitch : {0.0, 15.0, 30.0, 45.0}) {
        const double a = pitch * M_PI / 180;
        const Vector3d dir = std::cos(a) * -out - std::sin(a) * Vector3d::UnitZ();
        for (const Vector3d& closing : {Vector3d(dir.cross(bar)), bar}) {
          if (!push && closing == bar) continue;
          Matrix3d r = Frame(closing, dir);
          const Matrix3d flipped = Frame(-closing, dir);
          if (Angle(flipped, now) < Angle(r, now)) r = flipped;
          const double clear = clearance(dir, r);
          if (clear > best) {
            best = clear;
            best_pose = {dir, r};
          }
        }
        if (best > kHandClearance) break;
      }
      return best_pose;
    };
    if (g.kind == SubgoalKind::kClose) {
      // push the block's front face with the closed fingertips (4 mm past the grip site) from
      // 4 cm in front of it to 8 mm past closed, where the joint's limit stops it; `at` puts the
      // fingertips `ahead` of where the face is when the drawer is closed
      const double q = w.JointPosition(object, joint);
      const double face = handle ? handle->half.y() : 0.0;  // the block's front, out from h
      auto at = [&](double ahead, const Vector3d& dir) {
        return Vector3d(h + (q + face + ahead) * out - 0.004 * dir);
      };
      // the hand comes down onto the start in the scene as it is; at the end, the drawer and what
      // rides in it have gone in with it
      const Isometry3d drawer = w.PartPose(object, j.part);
      auto rides = [&](int o) {
        const Vector3d p = drawer.inverse() * w.ObjectPose(o).translation();
        for (const sim::Site& site : inst.model->sites) {
          if (site.part == j.part && ((p - site.center).cwiseAbs() - site.half).maxCoeff() < 0.01) {
            return true;
          }
        }
        return false;
      };
      const std::vector<Obb> scene = SceneBoxes(w, [&](int o, int p) {
        return (o == object && p == j.part) || (!w.object(o).model->fixture && rides(o));
      });
      const Vector3d up(0, 0, 0.15);
      auto clearance = [&](const Vector3d& dir, const Matrix3d& r) {
        const Vector3d start = at(0.04 - q, dir), closed = at(-0.008, dir);
        return std::min(GripperClearance(scene, table_z, start, r, start + up, 0.0),
                        GripperClearance(scene, table_z, closed, r, closed + 0.03 * out, 0.0));
      };
      const auto [dir, rot] = facing(true, clearance);
      const Vector3d start = at(0.04 - q, dir), closed = at(-0.008, dir);
      Add(start + up, rot, 1, 0.015);
      Add(start, rot, 1, 0.008, 40);
      Add(closed, rot, 1, 0.008, 80);
      queue_.back().speed = 0.6;
      Add(closed + 0.08 * out + up, rot, -1, 0.02, 30);
      return;
    }
    if (approach) {
      // pinch the handle block top and bottom
      const std::vector<Obb> scene =
          SceneBoxes(w, [&](int o, int p) { return o == object && p == j.part; });
      const auto [in, rot] = facing(false, [&](const Vector3d& dir, const Matrix3d& r) {
        return GripperClearance(scene, table_z, h, r, h - 0.12 * dir, 0.0);
      });
      Add(h - 0.12 * in, rot, -1, 0.015);
      Add(h + 0.002 * in, rot, -1, 0.005, 50);
      queue_.back().speed = 0.5;
      queue_.back().ends_when_blocked = true;
      return;
    }
    Close(w.EefPos(), w.EefRot());
    // pull straight along the slide, holding the orientation the hand has on the handle
    Add(w.EefPos() + 0.17 * out, w.EefRot(), 1, 0.01, 80);
    queue_.back().speed = 0.4;
    Open(w.EefPos() + 0.17 * out, w.EefRot());
    Add(w.EefPos() + 0.25 * out, w.EefRot(), -1, 0.02, 30);
    return;
  }

  if (j.name == "button") {
    // the stove knob: pinch its grip bar from above, then twist about the vertical axis
    const Vector3d bar_axis = part.linear() * Vector3d::UnitX();
    const Matrix3d rot = TopDown(bar_axis.cross(Vector3d::UnitZ()), now);
    if (approach) {
      Add(h + Vector3d(0, 0, kPreGrasp), rot, -1, 0.01);
      Add(h, rot, -1, 0.005, 40);
      queue_.back().speed = 0.5;
      queue_.back().ends_when_blocked = true;
      return;
    }
    Close(w.EefPos(), rot);
    const Matrix3d twisted = AngleAxisd(1.2, Vector3d::UnitZ()).toRotationMatrix() * rot;
    Add(w.EefPos(), twisted, 1, 0.01, 50);
    queue_.back().speed = 0.4;
    Open(w.EefPos(), twisted);
    Add(w.EefPos() + Vector3d(0, 0, 0.1), twisted, -1, 0.02, 30);
    return;
  }

  // a hinged door: sweep a closed fist along the door's outer face toward q = 0 (Close), or
  // pull its handle round (Open)
  const Vector3d anchor = inst.base_pose * j.anchor;
  const double q = w.JointPosition(object, joint);
  const double radius = 0.2;
  auto point_at = [&](double angle, double side) {
    const Matrix3d r = inst.base_pose.linear() * AngleAxisd(angle, j.axis).toRotationMatrix();
    return Vector3d(anchor + radius * (r * Vector3d::UnitX()) + side * (r * Vector3d::UnitY()));
  };
  const Matrix3d rot = TopDown(now.col(0), now);
  const double z = anchor.z();
  if (g.kind == SubgoalKind::kClose) {
    const Vector3d start = point_at(q, -0.06);
    Add(Vector3d(start.x(), start.y(), z + 0.15), rot, 1, 0.015);
    Add(Vector3d(start.x(), start.y(), z), rot, 1, 0.008, 40);
    for (double a = q + 0.25; a < 0.1; a += 0.25) {
      const Vector3d p = point_at(std::min(a, 0.08), -0.045);
      Add(Vector3d(p.x(), p.y(), z), rot, 1, 0.01, 30);
      queue_.back().speed = 0.6;
    }
    const Vector3d p = point_at(0.08, -0.045);
    Add(Vector3d(p.x(), p.y(), z), rot, 1, 0.008, 30);
    Add(Vector3d(p.x(), p.y(), z) + 0.1 * (inst.base_pose.linear() * -Vector3d::UnitY()), rot, -1,
        0.02, 30);
    return;
  }
  throw std::logic_error("no primitive to open " + g.object);
}

void ScriptedExpert::Plan(int index) {
  const tasks::Subgoal& g = env_->spec().subgoals.at(index);
  switch (g.kind) {
    case SubgoalKind::kApproach:
      PlanApproach(g);
      break;
    case SubgoalKind::kLift:
      PlanLift();
      break;
    case SubgoalKind::kMoveTo:
      PlanMoveTo(g);
      break;
    case SubgoalKind::kPlace:
      PlanPlace(g);
      break;
    case SubgoalKind::kPush:
      PlanPush(g);
      break;
    case SubgoalKind::kOpen:
    case SubgoalKind::kClose:
    case SubgoalKind::kTurnOn:
      PlanArticulation(g);
      break;
  }
}

bool ScriptedExpert::Act(double action[7], int* subgoal) {
  const sim::World& w = env_->world();
  const int num = static_cast<int>(env_->spec().subgoals.size());
  while (queue_.empty()) {
    if (replan_) {  // room is made for the placement: now the subgoal itself
      replan_ = false;
      steps_ = 0;
      still_steps_ = -1;
      blocked_steps_ = -1;
      Plan(subgoal_);
      continue;
    }
    if (subgoal_ + 1 >= num) {
      for (int i = 0; i < 6; ++i) action[i] = 0;
      action[6] = -1;
      *subgoal = num;
      return false;
    }
    // a lift that holds nothing: approach again, with another grasp
    if (subgoal_ >= 1 && env_->spec().subgoals[subgoal_].kind == SubgoalKind::kLift &&
        env_->spec().subgoals[subgoal_ - 1].kind == SubgoalKind::kApproach &&
        w.grasped_object() != w.FindObject(env_->spec().subgoals[subgoal_].object) &&
        static_cast<int>(failed_grasps_.size()) < kGraspRetries) {
      failed_grasps_.push_back(last_grasp_);
      subgoal_ -= 2;
    }
    ++subgoal_;
    steps_ = 0;
    still_steps_ = -1;
    blocked_steps_ = -1;
    Plan(subgoal_);
  }
  const Waypoint& wp = queue_.front();
  const Vector3d dp = wp.pos - w.EefPos();
  const AngleAxisd dr(wp.rot * w.EefRot().transpose());
  const Vector3d rotvec = dr.angle() * dr.axis();
  // OSC_POSE moves the goal to current + 0.05 a (m) and Rot(0.5 a) · current: command the rest
  double noise[6] = {0, 0, 0, 0, 0, 0};
  if (config_.action_noise > 0) {
    std::normal_distribution<double> gauss(0, config_.action_noise);
    for (double& n : noise) n = gauss(rng_);
  }
  Vector3d turn = rotvec / 0.5;
  const double peak = turn.cwiseAbs().maxCoeff();
  if (peak > kMaxTurn) turn *= kMaxTurn / peak;
  for (int i = 0; i < 3; ++i) {
    action[i] = std::clamp(dp[i] / 0.05 + noise[i], -wp.speed, wp.speed);
    action[i + 3] = std::clamp(turn[i] + noise[i + 3], -1.0, 1.0);
  }
  action[6] = wp.gripper;
  *subgoal = subgoal_;
  ++steps_;
  const bool reached =
      wp.until_grasped ? w.grasped_object() >= 0 : dp.norm() < wp.tol && dr.angle() < 0.06;
  if (still_steps_ < 0 || (w.EefPos() - still_at_).norm() > kStillMove ||
      Angle(w.EefRot(), still_rot_) > kStillTurn) {
    still_at_ = w.EefPos();
    still_rot_ = w.EefRot();
    still_steps_ = 0;
  } else {
    ++still_steps_;
  }
  if (blocked_steps_ < 0 || dp.norm() < nearest_ - kStillMove) {
    nearest_ = dp.norm();
    blocked_steps_ = 0;
  } else {
    ++blocked_steps_;
  }
  const bool blocked = wp.ends_when_blocked && blocked_steps_ >= kBlockedSteps;
  const bool stuck = !wp.until_grasped && (still_steps_ >= kStillSteps || blocked);
  if ((steps_ >= wp.min_steps && (reached || stuck)) || steps_ >= wp.max_steps) {
    queue_.pop_front();
    steps_ = 0;
    still_steps_ = -1;
    blocked_steps_ = -1;
  }
  return true;
}

EpisodeResult RunEpisode(ScriptedExpert& expert, const std::vector<double>& init_state) {
  tasks::TaskEnv& env = expert.env();
  env.Reset(init_state);
  expert.Reset();
  EpisodeResult out;
  tasks::StepResult r;
  double action[7];
  int subgoal;
  do {
    expert.Act(action, &subgoal);
    r = env.Step(action);
    ++out.steps;
  } while (!r.success && !r.truncated);
  out.success = r.success;
  out.physics_error = r.physics_error;
  out.subgoal_done_steps = env.subgoal_done_step();
  return out;
}

}  // namespace hiroc::expert
