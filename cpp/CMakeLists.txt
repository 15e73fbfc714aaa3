# One small static library per subsystem; bindings/ and tests/cpp link them.
add_library(hiroc_common STATIC common/parallel.cc)
target_include_directories(hiroc_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(hiroc_common PUBLIC Threads::Threads)
hiroc_target_options(hiroc_common)

add_library(hiroc_tokenize STATIC tokenize/action_tokenizer.cc)
target_link_libraries(hiroc_tokenize PUBLIC hiroc_common)
hiroc_target_options(hiroc_tokenize)

add_library(hiroc_rl STATIC rl/advantages.cc rl/ppo_loss.cc)
target_link_libraries(hiroc_rl PUBLIC hiroc_common)
hiroc_target_options(hiroc_rl)


# Simulator: object library, Panda model and OSC controller, the ODE world.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)
add_library(hiroc_sim STATIC sim/object_model.cc sim/panda.cc sim/osc.cc sim/world.cc)
target_link_libraries(hiroc_sim PUBLIC hiroc_common Eigen3::Eigen PkgConfig::ODE)
hiroc_target_options(hiroc_sim)

# Tasks: BDDL specs, scenes, predicates and the subgoal tracker on top of the world.
add_library(hiroc_tasks STATIC tasks/bddl.cc tasks/task_spec.cc tasks/task_env.cc)
target_link_libraries(hiroc_tasks PUBLIC hiroc_sim)
hiroc_target_options(hiroc_tasks)

# Scripted expert: motion primitives over the subgoal plan, grasps checked by NLopt IK.
find_package(NLopt REQUIRED)
add_library(hiroc_expert STATIC expert/ik.cc expert/expert.cc)
target_link_libraries(hiroc_expert PUBLIC hiroc_tasks ${NLOPT_LIBRARIES})
hiroc_target_options(hiroc_expert)
