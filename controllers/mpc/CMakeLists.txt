# MPC (paper §III-B) and NMPC on Ipopt: parameters, design, the TNLPs, the solver set-up and the controller.
# Ipopt stays inside: no public header includes it (src/mpc_problem.hpp holds the TNLPs).
add_library(aero2_controllers_mpc STATIC src/mpc_params.cpp src/mpc_design.cpp src/mpc_problem.cpp
                                         src/mpc_solver.cpp src/mpc_controller.cpp src/dense_kkt_solver.cpp
    src/mpc_plugin.cpp)
target_include_directories(aero2_controllers_mpc PUBLIC include)
target_link_libraries(aero2_controllers_mpc PUBLIC aero2_controllers Threads::Threads
                      PRIVATE aero2_warnings PkgConfig::IPOPT LAPACK::LAPACK)
