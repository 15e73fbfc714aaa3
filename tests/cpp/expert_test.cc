// The scripted expert solves pick-and-place tasks from sampled init states within the episode
// limit, labels its steps with plan subgoals in order, and is deterministic without noise.
#include "cpp/expert/expert.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <tuple>
#include <vector>

namespace hiroc::expert {
namespace {

using tasks::LoadTask;
using tasks::StepResult;
using tasks::Suite;
using tasks::TaskEnv;

struct Episode {
  bool success = false;
  int steps = 0;
  std::vector<int> labels;                // the expert's subgoal per step
  std::vector<std::vector<double>> actions;
  std::vector<double> final_state;
};

Episode RunExpert(TaskEnv* env, const std::vector<double>& init, const ExpertConfig& config) {
  env->Reset(init);
  ScriptedExpert expert(env, config);
  expert.Reset();
  Episode ep;
  double action[7];
  for (int s = 0; s < env->spec().max_steps; ++s) {
    int subgoal = -1;
    expert.Act(action, &subgoal);
    for (double a : action) EXPECT_TRUE(std::isfinite(a));
    ep.labels.push_back(subgoal);
    ep.actions.emplace_back(action, action + 7);
    const StepResult r = env->Step(action);
    ep.steps = s + 1;
    if (r.physics_error) break;
    if (r.success) {
      ep.success = true;
      break;
    }
    if (r.truncated) break;
  }
  ep.final_state = env->GetState();
  return ep;
}

class SolvesTask : public testing::TestWithParam<std::tuple<Suite, int>> {};

TEST_P(SolvesTask, FromThreeSampledInitStates) {
  const auto [suite, id] = GetParam();
  TaskEnv env(LoadTask(HIROC_BDDL_ROOT, suite, id));
  const int num_subgoals = static_cast<int>(env.spec().subgoals.size());
  int solved = 0;
  for (uint64_t seed : {11u, 12u, 13u}) {
    const std::vector<double> init = env.SampleInitState(seed);
    const Episode ep = RunExpert(&env, init, ExpertConfig{});
    EXPECT_TRUE(ep.success) << env.spec().name << " seed " << seed << ": not solved in "
                            << ep.steps << " steps, stopped at subgoal " << env.subgoal_index()
                            << " of " << num_subgoals << ", expert at "
                            << (ep.labels.empty() ? -1 : ep.labels.back());
    EXPECT_LE(ep.steps, env.spec().max_steps);
    // turns are commanded at most 0.5 on each axis (kMaxTurn): the big ones spread over more steps
    for (const std::vector<double>& a : ep.actions) {
      for (int i = 3; i < 6; ++i) EXPECT_LE(std::abs(a[i]), 0.5 + 1e-12) << "turn " << a[i];
    }
    solved += ep.success;
    for (size_t i = 0; i < ep.labels.size(); ++i) {
      EXPECT_GE(ep.labels[i], 0);
      EXPECT_LE(ep.labels[i], num_subgoals);
      if (i > 0) {
        EXPECT_GE(ep.labels[i], ep.labels[i - 1]) << "label went back at step " << i;
      }
    }
    // the tracker's completion steps are in plan order too
    const std::vector<int>& done = env.subgoal_done_step();
    for (size_t i = 1; i < done.size(); ++i) {
      if (done[i] >= 0) {
        EXPECT_GE(done[i - 1], 0);
        EXPECT_GE(done[i], done[i - 1]);
      }
    }
    std::printf("%s seed %llu: %s in %d steps\n", env.spec().name.c_str(),
                static_cast<unsigned long long>(seed), ep.success ? "solved" : "FAILED", ep.steps);
  }
  EXPECT_EQ(solved, 3);
}

INSTANTIATE_TEST_SUITE_P(Libero, SolvesTask,
                         testing::Values(std::make_tuple(Suite::kSpatial, 0),
                                         std::make_tuple(Suite::kObject, 6),
                                         // the articulation primitives: a drawer pull, a knob twist
                                         std::make_tuple(Suite::kGoal, 0),
                                         std::make_tuple(Suite::kGoal, 7),
                                         // a sideways insertion through the microwave door
                                         std::make_tuple(Suite::kLong, 9),
                                         // a drawer pushed out, filled and pushed shut
                                         std::make_tuple(Suite::kLong, 3)),
                         [](const testing::TestParamInfo<SolvesTask::ParamType>& info) {
                           return tasks::SuiteName(std::get<0>(info.param)) + "_" +
                                  std::to_string(std::get<1>(info.param));
                         });

// The longest run of steps of the plan's subgoal `index` in which the expert commands the hand to
// move but it moves less than a millimetre: pressed against something (a tall bottle's top under
// the palm, the stove's top under the fingers) or stretched to the arm's reach.
int LongestStallOfTheSubgoal(TaskEnv* env, const std::vector<double>& init, int index) {
  env->Reset(init);
  ScriptedExpert expert(env, ExpertConfig{});
  expert.Reset();
  double action[7];
  int subgoal = 0, run = 0, longest = 0;
  for (int s = 0; s < env->spec().max_steps; ++s) {
    if (!expert.Act(action, &subgoal) || subgoal > index) break;
    const Eigen::Vector3d before = env->world().EefPos();
    const StepResult r = env->Step(action);
    const double commanded = Eigen::Vector3d(action[0], action[1], action[2]).norm();
    const bool stalled = commanded > 0.2 && (env->world().EefPos() - before).norm() < 0.001;
    run = stalled && subgoal == index ? run + 1 : 0;
    longest = std::max(longest, run);
    if (r.success || r.truncated || r.physics_error) break;
  }
  return longest;
}

// A demo's frames while the hand is blocked look alike, and what ends them (a step count) is not in
// them: on its way down to a grasp and on a carry, the expert moves on within a few steps of being
// blocked, so its demos hold few of them.
TEST(ScriptedExpert, MovesOnWithinAFewStepsOfBeingBlocked) {
  // (suite, task, subgoal): the approach to the tall bottles (object 2, 4, 7, 9; goal 2's wine
  // bottle), whose tops stop the palm; to goal 3's bowl beside the stove, whose top stops the
  // fingers on the way down to the pre-grasp point; Spatial 6's carry to a plate beyond reach
  // (15-17 blocked steps on about half its sampled states before the rule, seed 6 among them)
  for (const auto& [suite, id, subgoal, seed] :
       {std::make_tuple(Suite::kObject, 2, 0, 11), std::make_tuple(Suite::kObject, 4, 0, 11),
        std::make_tuple(Suite::kObject, 7, 0, 11), std::make_tuple(Suite::kObject, 9, 0, 11),
        std::make_tuple(Suite::kGoal, 2, 0, 11), std::make_tuple(Suite::kGoal, 3, 2, 11),
        std::make_tuple(Suite::kSpatial, 6, 2, 6)}) {
    TaskEnv env(LoadTask(HIROC_BDDL_ROOT, suite, id));
    const std::vector<double> init = env.SampleInitState(seed);
    EXPECT_LE(LongestStallOfTheSubgoal(&env, init, subgoal), 6) << env.spec().name;
    EXPECT_TRUE(RunExpert(&env, init, ExpertConfig{}).success) << env.spec().name;
  }
}

TEST(ScriptedExpert, NoiselessRunsAreBitIdentical) {
  TaskEnv env(LoadTask(HIROC_BDDL_ROOT, Suite::kSpatial, 0));
  const std::vector<double> init = env.SampleInitState(21);
  ExpertConfig config;
  config.action_noise = 0;
  config.seed = 1;
  const Episode a = RunExpert(&env, init, config);
  config.seed = 2;  // the seed only feeds the noise
  const Episode b = RunExpert(&env, init, config);
  EXPECT_EQ(a.steps, b.steps);
  EXPECT_EQ(a.labels, b.labels);
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_EQ(a.final_state, b.final_state);
}

TEST(ScriptedExpert, NoiseChangesTheActions) {
  TaskEnv env(LoadTask(HIROC_BDDL_ROOT, Suite::kSpatial, 0));
  const std::vector<double> init = env.SampleInitState(21);
  env.Reset(init);
  double clean[7], noisy[7];
  int sg = 0;
  ScriptedExpert plain(&env, ExpertConfig{});
  plain.Act(clean, &sg);
  ExpertConfig config;
  config.action_noise = 0.2;
  config.seed = 3;
  ScriptedExpert jitter(&env, config);
  jitter.Act(noisy, &sg);
  EXPECT_EQ(sg, 0);
  bool differs = false;
  for (int i = 0; i < 6; ++i) differs = differs || clean[i] != noisy[i];
  EXPECT_TRUE(differs);
  EXPECT_EQ(clean[6], noisy[6]);
}

TEST(RunEpisode, IsTheExpertLoopFromAResetAndRepeats) {
  TaskEnv env(LoadTask(HIROC_BDDL_ROOT, Suite::kSpatial, 0));
  const std::vector<double> init = env.SampleInitState(11);
  const Episode by_hand = RunExpert(&env, init, ExpertConfig{});
  const std::vector<int> done_by_hand = env.subgoal_done_step();
  ScriptedExpert expert(&env, ExpertConfig{});
  for (int repeat = 0; repeat < 2; ++repeat) {  // it resets the env and the expert itself
    const EpisodeResult r = RunEpisode(expert, init);
    EXPECT_TRUE(r.success);
    EXPECT_FALSE(r.physics_error);
    EXPECT_EQ(r.steps, by_hand.steps);
    EXPECT_EQ(r.subgoal_done_steps, done_by_hand);
    EXPECT_EQ(env.GetState(), by_hand.final_state);
  }
}

TEST(ScriptedExpert, FinishedPlanHoldsWithTheGripperOpen) {
  TaskEnv env(LoadTask(HIROC_BDDL_ROOT, Suite::kSpatial, 0));
  const std::vector<double> init = env.SampleInitState(11);
  env.Reset(init);
  ScriptedExpert expert(&env, ExpertConfig{});
  double action[7];
  int sg = 0;
  bool more = true;
  int steps = 0;
  for (; steps < 400 && more; ++steps) {
    more = expert.Act(action, &sg);
    if (more) env.Step(action);
  }
  ASSERT_FALSE(more) << "the plan never finished";
  EXPECT_EQ(sg, static_cast<int>(env.spec().subgoals.size()));
  for (int i = 0; i < 6; ++i) EXPECT_EQ(action[i], 0.0);
  EXPECT_EQ(action[6], -1.0);
}

}  // namespace
}  // namespace hiroc::expert
