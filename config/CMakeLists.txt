# Strict YAML reading, used by every module's own parser (yaml-cpp stays behind config_node.cpp).
add_library(aero2_config STATIC src/config_node.cpp src/file_hash.cpp src/program_exit.cpp)
target_include_directories(aero2_config PUBLIC include)
# program_exit.cpp logs through aero2_base (the programs' one logger).
target_link_libraries(aero2_config PUBLIC yaml-cpp PRIVATE aero2_base aero2_warnings)
# The installed share folder, the second place a configuration's relative file paths are looked up.
target_compile_definitions(aero2_config PRIVATE AERO2_INSTALL_SHARE_DIR="${CMAKE_INSTALL_FULL_DATADIR}/aero2")
