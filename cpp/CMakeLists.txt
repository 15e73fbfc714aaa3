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

# Image work on OpenCV: LIBERO-Plus sensor noise, PNG and mp4 writing. Debian ships
# OpenCVConfig.cmake only in the full libopencv-dev; with the per-module -dev packages that
# scripts/setup.sh installs, find the headers and libraries directly.
find_package(OpenCV QUIET COMPONENTS core imgproc imgcodecs videoio)
if(NOT OpenCV_FOUND)
  find_path(OpenCV_INCLUDE_DIRS opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
  set(OpenCV_LIBS)
  foreach(module videoio imgcodecs imgproc core)
    find_library(OpenCV_${module}_LIBRARY opencv_${module} REQUIRED)
    list(APPEND OpenCV_LIBS ${OpenCV_${module}_LIBRARY})
  endforeach()
endif()
add_library(hiroc_imgproc STATIC render/sensor_noise.cc render/media.cc)
target_include_directories(hiroc_imgproc SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(hiroc_imgproc PUBLIC hiroc_common ${OpenCV_LIBS})
hiroc_target_options(hiroc_imgproc)

# Rendering: a headless GL context (OSMesa or EGL, opened at run time) and the batched scene
# renderer. Only GL/EGL headers are needed to build.
add_library(hiroc_render STATIC render/gl_context.cc render/mesh.cc render/textures.cc
            render/scene_renderer.cc)
target_link_libraries(hiroc_render PUBLIC hiroc_tasks ${CMAKE_DL_LIBS})
hiroc_target_options(hiroc_render)

# Env pool: many task envs stepped on the thread pool and rendered in one batch.
add_library(hiroc_vec STATIC vec/env_pool.cc)
target_link_libraries(hiroc_vec PUBLIC hiroc_render hiroc_imgproc)
hiroc_target_options(hiroc_vec)
