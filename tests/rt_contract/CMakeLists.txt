# The real-time contract as a test (docs/architecture.md, "Real-time rules"): its own executable, because its
# counting hooks replace malloc, operator new and the pthread lock functions for the whole process.
#   aero2_rt_watch            the hooks (rt_watch.cpp, syscall_watch.cpp), an object library: their
#                             definitions must be in the executable itself (see rt_watch.hpp)
#   aero2_rt_contract_tests   the contract over every controller, backend and hand-off (test_rt_contract.cpp)
# Left out of sanitizer builds: ASan and TSan replace the same functions, and the two replacements would fight.
if(CMAKE_CXX_FLAGS MATCHES "-fsanitize")
  message(STATUS "tests/rt_contract: skipped under sanitizers (they replace malloc and the locks themselves)")
  return()
endif()

add_library(aero2_rt_watch OBJECT rt_watch.cpp syscall_watch.cpp)
target_link_libraries(aero2_rt_watch PRIVATE aero2_warnings)
target_link_libraries(aero2_rt_watch PUBLIC ${CMAKE_DL_LIBS})

add_executable(aero2_rt_contract_tests ${PROJECT_SOURCE_DIR}/tests/test_main.cpp test_rt_contract.cpp
                                       test_rt_contract_two_dof.cpp)
target_link_libraries(aero2_rt_contract_tests PRIVATE aero2_rt_watch aero2_daemon aero2_system Catch2::Catch2
                                                      aero2_warnings)
target_include_directories(aero2_rt_contract_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(aero2_rt_contract_tests PRIVATE AERO2_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                           AERO2_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
# -rdynamic: the hooks must be in the dynamic symbol table for the shared libraries (libstdc++, Ipopt, a
# dlopen()ed libhil) to bind to them, and the reports name the product's functions through it.
set_target_properties(aero2_rt_contract_tests PROPERTIES ENABLE_EXPORTS ON)
# Bound at start: the seccomp supervisor thread must not resolve a symbol lazily while a watched thread waits.
target_link_options(aero2_rt_contract_tests PRIVATE -Wl,-z,now)
add_dependencies(aero2_rt_contract_tests hil_emulated)
catch_discover_tests(aero2_rt_contract_tests PROPERTIES TIMEOUT 300)

# The check fails on a deliberate allocation: the controller case run with two contract-breaking controllers
# in the registry must fail, saying how many calls and in which function.
set(AERO2_RT_DELIBERATE_OUT ${CMAKE_CURRENT_BINARY_DIR}/deliberate.txt)
add_test(NAME rt_contract.fails_on_deliberate_allocation
         COMMAND bash -c "AERO2_RT_CONTRACT_DELIBERATE=1 $<TARGET_FILE:aero2_rt_contract_tests> 'RT contract: every registered controller*' >${AERO2_RT_DELIBERATE_OUT} 2>&1; rc=$?; cat ${AERO2_RT_DELIBERATE_OUT}; test $rc -ne 0 && grep -Eq '^rt_contract_allocating \\(sim backend\\) +10000 ticks: 9999 heap allocations, 9999 heap releases, 0 mutex operations' ${AERO2_RT_DELIBERATE_OUT} && grep -q 'aero2::rt_contract::AllocatingController::update' ${AERO2_RT_DELIBERATE_OUT} && grep -Eq '^rt_contract_locking \\(sim backend\\) +10000 ticks: 0 heap allocations, 0 heap releases, 19998 mutex operations' ${AERO2_RT_DELIBERATE_OUT} && grep -q 'aero2::rt_contract::LockingController::update' ${AERO2_RT_DELIBERATE_OUT}")
set_tests_properties(rt_contract.fails_on_deliberate_allocation PROPERTIES TIMEOUT 300)
