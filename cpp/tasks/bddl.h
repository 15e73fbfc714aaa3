// Reader for LIBERO's BDDL task files (a PDDL-like s-expression format): the scene's fixtures and
// objects, placement regions, and the init and goal predicates. The 40 files ship in
// python/hiroc/assets/libero/bddl (MIT, LIBERO).
#pragma once

#include <array>
#include <string>
#include <vector>

namespace hiroc::tasks {

struct Region {
  std::string name;    // as written, e.g. "top_region"
  std::string target;  // the fixture or object it sits on, e.g. "wooden_cabinet_1"
  std::vector<std::array<double, 4>> ranges;  // (x_min, y_min, x_max, y_max) on the target
  std::vector<std::array<double, 2>> yaw;     // (min, max) yaw rotations, if given
  // Name the predicates use: target + "_" + name ("wooden_cabinet_1_top_region").
  std::string FullName() const { return target + "_" + name; }
};

struct Entity {
  std::string name;      // instance, e.g. "moka_pot_2"
  std::string category;  // e.g. "moka_pot"
};

struct Predicate {
  std::string op;  // lower case: on, in, open, close, turnon, turnoff
  std::vector<std::string> args;
};

struct BddlProblem {
  std::string problem;
  std::string language;  // the file's own (:language ...) text; LIBERO's instruction comes from the name
  std::vector<Region> regions;
  std::vector<Entity> fixtures;
  std::vector<Entity> objects;
  std::vector<std::string> objects_of_interest;
  std::vector<Predicate> init;
  std::vector<Predicate> goal;  // the conjuncts of (And ...)
};

// Parses BDDL text; throws std::invalid_argument naming `source` and the problem.
BddlProblem ParseBddl(const std::string& text, const std::string& source);
BddlProblem ReadBddlFile(const std::string& path);

}  // namespace hiroc::tasks
