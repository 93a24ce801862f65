# aero2-ident: the fit of the pitch model to identification recordings (docs/identification.md). Above
# daemon/ (its recording reader) and eval/ (the PLplot figures), beside train/ and sweep/.
find_package(nlohmann_json 3 REQUIRED)
add_library(aero2_ident STATIC src/recording.cpp src/fit.cpp src/outputs.cpp src/simulated_bench.cpp
            src/two_dof_fit.cpp)
target_include_directories(aero2_ident PUBLIC include)
target_link_libraries(aero2_ident PUBLIC aero2_sim aero2_controllers aero2_controllers_mpc aero2_system Eigen3::Eigen PkgConfig::IPOPT
                      PRIVATE aero2_daemon aero2_eval nlohmann_json::nlohmann_json aero2_warnings)

add_executable(aero2-ident src/aero2_ident_main.cpp)
target_link_libraries(aero2-ident PRIVATE aero2_ident aero2_system aero2_cli aero2_warnings)
install(TARGETS aero2-ident RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The fit's wall time for a 120-s recording (docs/identification.md "Wall time").
add_executable(aero2-ident-bench src/ident_bench_main.cpp)
target_link_libraries(aero2-ident-bench PRIVATE aero2_ident aero2_eval aero2_cli aero2_warnings)
