pkg_check_modules(PLPLOT_CXX REQUIRED IMPORTED_TARGET plplot-c++)

add_library(aero2_eval STATIC src/metrics.cpp src/evaluation.cpp src/report.cpp src/plot.cpp
                              src/tracking_limit.cpp src/preview_limit.cpp src/reference_table.cpp
                              src/result_bounds.cpp
                              src/parallel_runs.cpp src/plant_variants.cpp src/robustness.cpp
                              src/baseline.cpp src/identification_run.cpp src/profile_runs.cpp)
# The 2-DOF step protocol with the MIMO LQI (docs/two-dof.md).
target_sources(aero2_eval PRIVATE src/two_dof_protocol.cpp)
target_include_directories(aero2_eval PUBLIC include)
# Ipopt privately: preview_limit.cpp's LP check on the linear model (no public header includes it).
target_link_libraries(aero2_eval PUBLIC aero2_system aero2_rt PRIVATE aero2_warnings PkgConfig::PLPLOT_CXX
                                                                 PkgConfig::IPOPT)

add_executable(aero2-eval src/aero2_eval_main.cpp src/eval_modes.cpp src/reference_mode.cpp)
target_link_libraries(aero2-eval PRIVATE aero2_eval aero2_cli aero2_warnings)
install(TARGETS aero2-eval RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# MPC solve-time and tick-cost benchmark (docs/mpc.md).
add_executable(aero2-mpc-bench src/mpc_bench_main.cpp)
target_link_libraries(aero2-mpc-bench PRIVATE aero2_eval aero2_cli aero2_warnings)
