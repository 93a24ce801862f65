# aero2d and aero2ctl (docs/daemon.md, docs/protocol.md).
find_package(nlohmann_json 3 REQUIRED)

# Everything of aero2d except main(): telemetry, recording, control socket, the service itself (the tests
# link it too).
add_library(aero2_daemon STATIC src/telemetry_sender.cpp src/sample_recorder.cpp src/control_socket_server.cpp
                                src/service_notifier.cpp src/plant_service.cpp src/run_state_store.cpp src/commissioning.cpp
                                src/control_commands.cpp src/plant_commands.cpp src/status_report.cpp
                                src/loop_supervisor.cpp src/plant_lifecycle.cpp src/reply_text.cpp)
target_include_directories(aero2_daemon PUBLIC include)
target_link_libraries(aero2_daemon PUBLIC aero2_system aero2_base nlohmann_json::nlohmann_json Threads::Threads
                      PRIVATE aero2_warnings)
if(SYSTEMD_FOUND)
  # sd_notify READY/STATUS/WATCHDOG; without libsystemd the daemon builds and runs without notifications.
  target_link_libraries(aero2_daemon PRIVATE PkgConfig::SYSTEMD)
  target_compile_definitions(aero2_daemon PUBLIC AERO2_HAVE_SYSTEMD=1)
endif()

add_executable(aero2d src/aero2d_main.cpp)
target_link_libraries(aero2d PRIVATE aero2_daemon aero2_cli spdlog::spdlog aero2_warnings)

add_executable(aero2ctl src/aero2ctl_main.cpp)
target_link_libraries(aero2ctl PRIVATE aero2_daemon aero2_cli spdlog::spdlog aero2_warnings)

install(TARGETS aero2d aero2ctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
