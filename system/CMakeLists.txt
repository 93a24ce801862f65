# The wiring of a whole process from one file: SystemConfig, the daemon's sections and the backend/controller
# factories. Above every module it wires; below the programs (eval, train, daemon, plant).
add_library(aero2_system STATIC src/system_config.cpp src/daemon_config.cpp src/controller_registry.cpp
                                src/profile_file.cpp)
target_include_directories(aero2_system PUBLIC include)
target_link_libraries(aero2_system PUBLIC aero2_config aero2_sim aero2_hal aero2_controllers aero2_rt
                      PRIVATE aero2_warnings)
