// The scripted expert: runs a task's subgoal plan with motion primitives (top-down and
// horizontal grasps, carry, place, pull, push, twist, sweep) whose grasp poses are picked by
// NLopt IK (reachable inside the joint limits, links clear of the table). It emits actions in
// the policy's 7-dim space and, for every step, the plan subgoal it is working on.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <deque>
#include <random>
#include <string>
#include <vector>

#include "cpp/tasks/task_env.h"

namespace hiroc::expert {

struct ExpertConfig {
  double action_noise = 0;  // std of Gaussian noise on the 6 motion dims (diverse demos)
  uint64_t seed = 0;
};

class ScriptedExpert {
 public:
  ScriptedExpert(tasks::TaskEnv* env, const ExpertConfig& config = {});

  void Reset();  // call after every env reset
  // The next action and the subgoal it serves; returns false once the plan is finished (the
  // action is then a hold with the gripper open).
  bool Act(double action[7], int* subgoal);
  tasks::TaskEnv& env() const { return *env_; }  // the env this expert drives

 private:
  struct Waypoint {
    Eigen::Vector3d pos;
    Eigen::Matrix3d rot;
    double gripper = -1;  // -1 open, +1 close
    double tol = 0.008;   // m
    double speed = 1.0;   // action magnitude cap
    int min_steps = 0;
    int max_steps = 60;
    bool until_grasped = false;  // done as soon as the grasp assist holds something
    // a waypoint the hand gains nothing by pressing on when blocked: the way down onto a grasp
    // (to the pre-grasp point, and from it; the palm on a tall bottle's top, the fingers on the
    // stove beside a bowl) and the carry to above a target out of reach; it ends within
    // kBlockedSteps of being blocked
    bool ends_when_blocked = false;
  };

  void Plan(int index);
  void PlanApproach(const tasks::Subgoal& g);
  // Queues the moves that make room for `place` first (a drawer pushed out to its limit) and has
  // the current subgoal planned again after them; false when there is room.
  bool MakeRoom(const tasks::Subgoal& place);
  void PlanArticulation(const tasks::Subgoal& g);
  void PlanLift();
  void PlanMoveTo(const tasks::Subgoal& g);
  void PlanPlace(const tasks::Subgoal& g);
  void PlanPush(const tasks::Subgoal& g);
  void Add(const Eigen::Vector3d& pos, const Eigen::Matrix3d& rot, double gripper,
           double tol = 0.008, int max_steps = 60);
  void Close(const Eigen::Vector3d& pos, const Eigen::Matrix3d& rot);  // grip in place
  void Open(const Eigen::Vector3d& pos, const Eigen::Matrix3d& rot);   // let go in place
  // The grasp frame for a horizontal closing axis, rotated as little as possible from `from`.
  Eigen::Matrix3d TopDown(Eigen::Vector3d closing, const Eigen::Matrix3d& from) const;
  bool Reachable(const Eigen::Vector3d& pos, const Eigen::Matrix3d& rot) const;
  // Where the held object's bottom must go for the target (object, site) and the target centre;
  // into a region partly covered from above (`covered` set), the clearest spot to come down on.
  void TargetSurface(const tasks::Subgoal& g, Eigen::Vector3d* center, double* surface,
                     bool* covered = nullptr) const;
  // Unit direction an object enters `target` along (zero: from above).
  Eigen::Vector3d Entry(const std::string& target) const;
  // For a sideways insertion: the grip position that sets the held object (its origin at
  // grip + `offset`, its bottom `lift` below the grip) down `depth` past the region's near face.
  Eigen::Vector3d Inserted(const tasks::Subgoal& place, const Eigen::Vector3d& offset, double lift,
                           double depth) const;

  tasks::TaskEnv* env_;
  ExpertConfig config_;
  std::mt19937_64 rng_;
  std::deque<Waypoint> queue_;
  int subgoal_ = -1;
  int steps_ = 0;
  // the hand's pose when it last moved 2 mm or turned 0.02 rad in this waypoint, and the steps
  // since (-1: none yet, the next step sets it): a waypoint the arm has stopped short of
  // (stretched to a joint limit, or pressed against something) is given up
  Eigen::Vector3d still_at_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d still_rot_ = Eigen::Matrix3d::Identity();
  int still_steps_ = -1;
  // the hand's distance (m) to this waypoint when it last came kStillMove nearer, and the steps
  // since (-1: none yet)
  double nearest_ = 0;
  int blocked_steps_ = -1;
  double held_span_ = 0.06;  // the fingers' half span on the grasp PlanApproach chose
  // grasps that closed on nothing this episode (grip point, hand frame): the retry avoids them
  std::vector<std::pair<Eigen::Vector3d, Eigen::Matrix3d>> failed_grasps_;
  std::pair<Eigen::Vector3d, Eigen::Matrix3d> last_grasp_;
  // plan the current subgoal again once the queue is done (MakeRoom's moves came first)
  bool replan_ = false;
};

struct EpisodeResult {
  bool success = false;
  bool physics_error = false;
  int steps = 0;
  std::vector<int> subgoal_done_steps;  // the step each plan subgoal was completed, -1 if not
};

// One whole episode: resets the expert's env to `init_state` and the expert, then lets the expert
// act until the task succeeds or the episode is truncated (step limit or physics fault).
EpisodeResult RunEpisode(ScriptedExpert& expert, const std::vector<double>& init_state);

}  // namespace hiroc::expert
