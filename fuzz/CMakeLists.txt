# Fuzzing (docs/reliability.md): the entry points, the replay driver the normal build tests with, and, with
# AERO2_FUZZ=ON (clang, scripts/fuzz.sh), one libFuzzer binary per target.
set(AERO2_FUZZ_TARGETS config safetensors control_request can_frame recording)

add_library(aero2_fuzz_targets STATIC fuzz_targets.cpp)
target_include_directories(aero2_fuzz_targets PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(aero2_fuzz_targets PUBLIC aero2_daemon aero2_system PRIVATE aero2_warnings)

if(AERO2_FUZZ)
  foreach(target IN LISTS AERO2_FUZZ_TARGETS)
    add_executable(aero2_fuzz_${target} libfuzzer_main.cpp)
    target_compile_definitions(aero2_fuzz_${target} PRIVATE AERO2_FUZZ_TARGET=${target})
    target_link_libraries(aero2_fuzz_${target} PRIVATE aero2_fuzz_targets)
    target_link_options(aero2_fuzz_${target} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

add_executable(aero2_fuzz_replay replay_main.cpp)
target_link_libraries(aero2_fuzz_replay PRIVATE aero2_fuzz_targets aero2_warnings)

if(AERO2_BUILD_TESTS)
  # Every input that ever found a defect (fuzz/corpus/<target>/) and the seeds scripts/fuzz.sh starts from.
  set(seeds_config ${PROJECT_SOURCE_DIR}/configs)
  set(seeds_safetensors ${PROJECT_SOURCE_DIR}/policies ${PROJECT_SOURCE_DIR}/tests/data)
  foreach(target IN LISTS AERO2_FUZZ_TARGETS)
    add_test(NAME fuzz_replay_${target}
             COMMAND aero2_fuzz_replay ${target} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target} ${seeds_${target}})
  endforeach()
  # The harnesses themselves, built with clang (libFuzzer) in a tree of their own, so that code only clang
  # refuses cannot break `make fuzz` unnoticed again (issue 30; cost in docs/reliability.md "Fuzzing").
  add_test(NAME fuzz_harnesses_build_with_clang
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/clang_build_check.sh ${PROJECT_SOURCE_DIR}
                   ${CMAKE_BINARY_DIR}/fuzz-clang-check)
  set_tests_properties(fuzz_harnesses_build_with_clang PROPERTIES TIMEOUT 1800 PROCESSORS 1)
endif()
