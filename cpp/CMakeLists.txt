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

add_library(hiroc_tasks STATIC tasks/bddl.cc tasks/task_spec.cc)
target_link_libraries(hiroc_tasks PUBLIC hiroc_common)
hiroc_target_options(hiroc_tasks)
