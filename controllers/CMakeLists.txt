find_package(nlohmann_json 3 REQUIRED)
add_library(aero2_controllers STATIC src/linear_design.cpp src/lqi_controller.cpp src/fast_tracking_controller.cpp
                                     src/external_controller.cpp)
# The identification experiment (docs/identification.md): its plans and the `identify` controller.
target_sources(aero2_controllers PRIVATE src/excitation_plan.cpp src/identification_controller.cpp)
# PPO runtime: safetensors reader/writer, the frozen policy, its observation and the controller.
target_sources(aero2_controllers PRIVATE src/safetensors.cpp src/ppo_observation.cpp src/ppo_policy.cpp
                                         src/ppo_controller.cpp)
target_include_directories(aero2_controllers PUBLIC include)
# MPC (paper §III-B) and NMPC on Ipopt: design, the TNLPs, the solver set-up and the controller.
target_sources(aero2_controllers PRIVATE src/mpc_params.cpp src/mpc_design.cpp src/mpc_problem.cpp
                                         src/mpc_solver.cpp src/mpc_controller.cpp src/dense_kkt_solver.cpp)
# The preview-optimal trajectory of a known reference (direct transcription on Ipopt, docs/limit.md).
target_sources(aero2_controllers PRIVATE src/preview_plan.cpp src/preview_tracking_controller.cpp)
# PUBLIC: mpc_problem.hpp (the TNLPs, used by the tests) includes Ipopt's headers.
target_link_libraries(aero2_controllers PUBLIC PkgConfig::IPOPT Threads::Threads)
target_link_libraries(aero2_controllers PUBLIC aero2_base aero2_config aero2_sim Eigen3::Eigen
                      PRIVATE aero2_warnings nlohmann_json::nlohmann_json ${SLICOT_LIBRARY} LAPACK::LAPACK gfortran)
