# A controller in another process (docs/external.md): the socket server, the process it may spawn, the
# LQI fallback.
add_library(aero2_controllers_external STATIC src/external_controller.cpp
    src/external_plugin.cpp)
target_include_directories(aero2_controllers_external PUBLIC include)
target_link_libraries(aero2_controllers_external PUBLIC aero2_controllers Threads::Threads
                      PRIVATE aero2_warnings nlohmann_json::nlohmann_json)
