find_package(Catch2 2 REQUIRED)
include(Catch)

# One Catch2 executable for the unit and integration tests; ctest sees each TEST_CASE separately.
file(GLOB AERO2_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(aero2_tests test_main.cpp ${AERO2_TEST_SOURCES})
target_link_libraries(aero2_tests PRIVATE aero2_eval aero2_system aero2_cli Catch2::Catch2 aero2_warnings)
# test_mpc.cpp checks the TNLPs themselves: the MPC leaf's private header (controllers/mpc/src) and Ipopt.
target_include_directories(aero2_tests PRIVATE ${PROJECT_SOURCE_DIR}/controllers/mpc/src)
target_link_libraries(aero2_tests PRIVATE PkgConfig::IPOPT)
# A controller folder may carry its own tests (controllers/DIR/test_*.cpp, e.g. the worked example's): compiled
# here when the folder is built, with its private headers (DIR/src) and the tests' harnesses on their include path.
get_property(controller_folders GLOBAL PROPERTY AERO2_CONTROLLER_FOLDERS)
foreach(folder IN LISTS controller_folders)
  file(GLOB folder_tests CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/controllers/${folder}/test_*.cpp)
  if(folder_tests)
    target_sources(aero2_tests PRIVATE ${folder_tests})
    set_source_files_properties(
      ${folder_tests} PROPERTIES INCLUDE_DIRECTORIES
                                 "${PROJECT_SOURCE_DIR}/controllers/${folder}/src;${CMAKE_CURRENT_SOURCE_DIR}")
  endif()
endforeach()
add_dependencies(aero2_tests aero2-eval aero2-mpc-bench aero2-plant)  # tests/test_cli_help.cpp runs them
# The PPO trainer's pieces (tests/test_ppo*.cpp).
target_link_libraries(aero2_tests PRIVATE aero2_train)
add_dependencies(aero2_tests aero2-train)  # the CLI test runs it
# The daemon's pieces (tests/test_daemon*.cpp, test_control_socket*.cpp run the real aero2d and aero2ctl).
target_link_libraries(aero2_tests PRIVATE aero2_daemon)
add_dependencies(aero2_tests aero2d aero2ctl)
# aero2-sweep's pieces (tests/test_sweep.cpp runs the real aero2-sweep and aero2-eval).
target_link_libraries(aero2_tests PRIVATE aero2_sweep)
add_dependencies(aero2_tests aero2-sweep)
# The identification fit (tests/test_ident.cpp runs the real aero2-ident).
target_link_libraries(aero2_tests PRIVATE aero2_ident)
add_dependencies(aero2_tests aero2-ident)
target_compile_definitions(aero2_tests PRIVATE AERO2_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                               AERO2_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
catch_discover_tests(aero2_tests PROPERTIES TIMEOUT 300)
# A test name with ';' is cut by CMake's lists: its ctest entry runs nothing and passes (16 did).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME test_names_are_whole_for_ctest COMMAND Python3::Interpreter
                                                     ${PROJECT_SOURCE_DIR}/scripts/check_test_names.py
                                                     $<TARGET_FILE:aero2_tests>)
add_subdirectory(emulated_hil)
add_subdirectory(rt_contract)  # the real-time contract (docs/architecture.md, "Real-time rules")

# The layers (docs/architecture.md "Layers"): no include or link points upward, the RT-path folders do not
# log, and the doc's table is the one the script generates; the second entry proves the check fails on a
# deliberate bad edge (a temporary copy of the tree).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME check_layers COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_layers.py
                                   --root ${PROJECT_SOURCE_DIR} --check-doc docs/architecture.md)
add_test(NAME check_layers_fails_on_bad_edges
         COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/test_check_layers.py)
# Issue 29's reference set (configs/references/) is what scripts/make_references.py writes, byte for byte: the
# script is the record of how the files (the random steps' seeds) were made.
add_test(NAME references_are_the_script_output
         COMMAND bash -c "out=$(mktemp -d) && python3 scripts/make_references.py --out \"$out\" && diff -r \"$out\" configs/references; rc=$?; rm -rf \"$out\"; exit $rc"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})

# The Slurm path of aero2-sweep on the test's own single-node cluster (scripts/slurm-local.sh), compared
# byte for byte with `aero2-sweep run --jobs 2` (docs/sweeps.md). Needs root, munge and slurm-wlm
# (scripts/install-deps.sh); fails saying why when a daemon cannot start.
add_test(NAME sweep.slurm_matches_local
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/sweep/slurm_sweep_test.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                 ${PROJECT_SOURCE_DIR})
# Both sweeps of tests/sweep/ (the evaluation and the training sweep) run on the one cluster; the lock keeps
# any other test that brings up a cluster from running at the same time.
set_tests_properties(sweep.slurm_matches_local PROPERTIES TIMEOUT 900 LABELS slurm RESOURCE_LOCK slurm_cluster)
# The generated Slurm scripts with a hostile --out under a stub sbatch (issue 30 case 7; docs/sweeps.md).
add_test(NAME sweep.slurm_scripts_quote_hostile_out
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/sweep/hostile_out_test.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                 ${PROJECT_SOURCE_DIR})
set_tests_properties(sweep.slurm_scripts_quote_hostile_out PROPERTIES TIMEOUT 300)

# The runnable examples of docs/external.md and docs/evaluation.md (--policy): aero2-eval in lockstep with the
# Python PD (configs/sim-external.yaml), and a second PPO policy as one more controller of the table.
# docs/external.md's command as written (only --out in the build folder). Issue 25 item 2: with worker
# processes (--runs-in process, or auto when MPC is on MUMPS) the runs bound the one socket path side by side
# and failed ("'python3' exited before it connected"); the second entry pins that path on any core count.
add_test(NAME examples.external_pd_in_aero2_eval
         COMMAND bash -c "rm -rf ${CMAKE_BINARY_DIR}/example-external && $<TARGET_FILE:aero2-eval> --config configs/sim-external.yaml --controller external --out ${CMAKE_BINARY_DIR}/example-external && grep -q '\"external\"' ${CMAKE_BINARY_DIR}/example-external/summary.json"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME examples.external_pd_in_worker_processes_one_at_a_time
         COMMAND bash -c "rm -rf ${CMAKE_BINARY_DIR}/example-external-proc && $<TARGET_FILE:aero2-eval> --config configs/sim-external.yaml --controller external --out ${CMAKE_BINARY_DIR}/example-external-proc --threads 2 --runs-in process --no-figures && grep -q '\"external\"' ${CMAKE_BINARY_DIR}/example-external-proc/summary.json"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(examples.external_pd_in_aero2_eval examples.external_pd_in_worker_processes_one_at_a_time
                     PROPERTIES RESOURCE_LOCK aero2_external_socket)
# Issue 25 item 7: the unit's command run by hand as another user, the socket's folder still root's, said a
# bare "Permission denied". The error names the user, the folder and the two ways out.
add_test(NAME aero2d_names_an_unwritable_socket_folder
         COMMAND bash -c "d=${CMAKE_BINARY_DIR}/root-only-run && mkdir -p $d && chmod 755 $d && ! runuser -u nobody -- $<TARGET_FILE:aero2d> --config ${PROJECT_SOURCE_DIR}/configs/sim.yaml --control-socket $d/aero2d.sock --duration 1 2>$d/err.txt; grep 'cannot bind' $d/err.txt | grep -q 'user 65534 may not create files in '$d'; under systemd RuntimeDirectory=aero2'"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME examples.policy_beside_the_shipped_ones
         COMMAND bash -c "$<TARGET_FILE:aero2-eval> --config configs/sim.yaml --controller mine --policy mine=policies/ppo_integral.safetensors --out ${CMAKE_BINARY_DIR}/example-policy --no-figures --quiet && grep -q '\"mine\"' ${CMAKE_BINARY_DIR}/example-policy/summary.json"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})

# aero2-eval --references (docs/results.md, docs/evaluation.md) on a 20-s sine beside the paper's profile, with
# `fast` and `preview` only: the table is written, each row has its preview limit, and `preview` meets issue
# 29's goal on both (within 1.15x, or 0.1 deg where the limit is below 0.5 deg).
add_test(NAME eval.references_small
         COMMAND bash -c "rm -rf ${CMAKE_BINARY_DIR}/references-small && $<TARGET_FILE:aero2-eval> --config configs/sim.yaml --controller fast --references tests/data/references_small --out ${CMAKE_BINARY_DIR}/references-small --quiet > /dev/null && python3 tests/check_references_small.py ${CMAKE_BINARY_DIR}/references-small/references.json"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})

# The scrape-latency measurement of docs/metrics.md ("Under abuse"), short (2 samples per row, no
# cyclictest), so that the script cannot rot; its numbers are not judged here (tests/test_metrics_endpoint.cpp
# holds the bounds).
add_test(NAME scripts.bench_scrape_short
         COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/bench_scrape.py --build ${CMAKE_BINARY_DIR}
                 --samples 2 --no-cyclictest --out ${CMAKE_BINARY_DIR}/bench-scrape-short)
set_tests_properties(scripts.bench_scrape_short PROPERTIES TIMEOUT 300)
# docs/bench.md §0 as written: `make package` for a bench (scripts/package.sh, its own Release tree in
# build-package beside the build folder, mostly ccache hits), installed into a temporary root with dpkg, the udev rule's ids,
# and the unit's ExecStart run as the service user against the emulated libhil (tests/package/).
add_test(NAME package.bench_unit_on_emulated_libhil
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package/bench_package_test.sh ${PROJECT_SOURCE_DIR}
                 ${CMAKE_BINARY_DIR})
set_tests_properties(package.bench_unit_on_emulated_libhil PROPERTIES TIMEOUT 1800 LABELS package
                     FIXTURES_SETUP aero2_deb)
# Issue 25: the same .deb installed into a clean root (a chroot of a minimal Debian 12 plus the package's
# declared dependencies, copied from this machine's packages) and run there; purge and the useradd path.
add_test(NAME package.clean_root
         COMMAND bash -c "bash ${CMAKE_CURRENT_SOURCE_DIR}/package/clean_root_test.sh ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}-package/aero2_*.deb")
set_tests_properties(package.clean_root PROPERTIES TIMEOUT 600 LABELS package FIXTURES_REQUIRED aero2_deb)

# Every command block of README.md and docs/ carries a doc-test marker (scripts/check_doc_commands.py): the
# markers are checked here, and each page's `run` blocks run as written in their own entry below.
add_test(NAME docs.command_markers
         COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_doc_commands.py --list
                 --source ${PROJECT_SOURCE_DIR} --build ${CMAKE_BINARY_DIR})
foreach(page README.md docs/architecture.md docs/controllers.md docs/daemon.md docs/evaluation.md docs/external.md docs/ppo.md docs/safety.md
             docs/two-dof.md)
  string(REGEX REPLACE "^docs/|\\.md$" "" stem "${page}")
  add_test(NAME docs.commands.${stem}
           COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_doc_commands.py --page ${page}
                   --source ${PROJECT_SOURCE_DIR} --build ${CMAKE_BINARY_DIR})
  set_tests_properties(docs.commands.${stem} PROPERTIES TIMEOUT 900 LABELS docs)
endforeach()
# The external controller's fixed socket; the daemon quick start's socket; results/ of `make run`.
set_tests_properties(docs.commands.controllers docs.commands.external PROPERTIES RESOURCE_LOCK aero2_external_socket)
set_tests_properties(docs.commands.README docs.commands.evaluation PROPERTIES RESOURCE_LOCK aero2_results_folder)
