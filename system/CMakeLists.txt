# The wiring of a whole process from one file: SystemConfig, the daemon's sections and the backend/controller
# factories, the controller registry and the reference-profile file loader. Above every module it wires; below
# the programs (eval, train, daemon, plant).
add_library(aero2_system STATIC src/system_config.cpp src/daemon_config.cpp src/controller_registry.cpp
                                src/profile_file.cpp)
target_include_directories(aero2_system PUBLIC include)
target_link_libraries(aero2_system PUBLIC aero2_config aero2_sim aero2_hal aero2_controllers aero2_rt
                      PRIVATE aero2_warnings)

# The built-in controllers: generated from the aero2_controller() lines of controllers/CMakeLists.txt, so that
# registering one needs no edit here (docs/controllers.md "Adding a controller").
get_property(plugins GLOBAL PROPERTY AERO2_CONTROLLER_PLUGINS)
get_property(plugin_libraries GLOBAL PROPERTY AERO2_CONTROLLER_LIBRARIES)
set(AERO2_PLUGIN_DECLARATIONS "")
set(AERO2_PLUGIN_CALLS "")
foreach(name IN LISTS plugins)
  string(APPEND AERO2_PLUGIN_DECLARATIONS "ControllerPlugin ${name}_plugin();\n")
  string(APPEND AERO2_PLUGIN_CALLS "      ctl::${name}_plugin(),\n")
endforeach()
list(REMOVE_DUPLICATES plugin_libraries)
configure_file(src/builtin_plugins.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/builtin_plugins.cpp @ONLY)
target_sources(aero2_system PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/builtin_plugins.cpp)
target_link_libraries(aero2_system PUBLIC ${plugin_libraries})
