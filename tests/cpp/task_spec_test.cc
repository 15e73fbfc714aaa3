// Task specs from the shipped BDDL files: every task loads and gets a plan; bad ids are named.
#include "cpp/tasks/task_spec.h"

#include <gtest/gtest.h>

#include <stdexcept>

namespace hiroc::tasks {
namespace {

TEST(TaskSpec, AllFortyTasksLoadWithPlans) {
  for (Suite s : {Suite::kSpatial, Suite::kObject, Suite::kGoal, Suite::kLong}) {
    for (int i = 0; i < kTasksPerSuite; ++i) {
      const TaskSpec t = LoadTask(HIROC_BDDL_ROOT, s, i);
      EXPECT_FALSE(t.language.empty());
      EXPECT_FALSE(t.subgoals.empty()) << t.name;
      EXPECT_EQ(t.max_steps, MaxSteps(s));
    }
  }
  EXPECT_EQ(LoadTask(HIROC_BDDL_ROOT, Suite::kLong, 2).language,
            "turn on the stove and put the moka pot on it");
}

TEST(TaskSpec, PickPlacePlan) {
  const TaskSpec t = LoadTask(HIROC_BDDL_ROOT, Suite::kObject, 1);
  ASSERT_EQ(t.subgoals.size(), 4u);
  EXPECT_EQ(t.subgoals[0].kind, SubgoalKind::kApproach);
  EXPECT_EQ(t.subgoals[0].object, "cream_cheese_1");
  EXPECT_EQ(t.subgoals[3].kind, SubgoalKind::kPlace);
  EXPECT_EQ(t.subgoals[3].target, "basket_1_contain_region");
  EXPECT_EQ(t.subgoals[3].text, "place the cream cheese in the basket");
}

TEST(TaskSpec, BadInputThrows) {
  EXPECT_THROW(LoadTask(HIROC_BDDL_ROOT, Suite::kGoal, 10), std::invalid_argument);
  EXPECT_THROW(ParseSuite("kitchen"), std::invalid_argument);
  EXPECT_THROW(LoadTask("/nonexistent", Suite::kGoal, 0), std::invalid_argument);
  EXPECT_THROW(ParseBddl("(define (problem P) (:goal (And (On a b))", "x"), std::invalid_argument);
}

}  // namespace
}  // namespace hiroc::tasks
