# Strict YAML reading (used by every module's own parser) ...
add_library(aero2_config STATIC src/config_node.cpp src/json_depth.cpp)
target_include_directories(aero2_config PUBLIC include)
target_link_libraries(aero2_config PUBLIC yaml-cpp PRIVATE aero2_warnings)

# ... and the wiring of a whole process from one file: SystemConfig and the backend/controller factories.
add_library(aero2_system STATIC src/system_config.cpp src/controller_registry.cpp)
target_include_directories(aero2_system PUBLIC include)
target_link_libraries(aero2_system PUBLIC aero2_config aero2_sim aero2_hal aero2_controllers aero2_rt aero2_daemon_config
                      PRIVATE aero2_warnings)
# The installed share folder, the second place a configuration's relative file paths are looked up.
target_compile_definitions(aero2_config PRIVATE AERO2_INSTALL_SHARE_DIR="${CMAKE_INSTALL_FULL_DATADIR}/aero2")
