add_library(aero2_rt STATIC src/control_loop.cpp src/reference_profile.cpp src/paper_profiles.cpp src/virtual_run.cpp src/loop_lifecycle.cpp
                            src/realtime_stats.cpp src/realtime_reference.cpp src/realtime_runner.cpp
                            src/safety_filter.cpp)
target_include_directories(aero2_rt PUBLIC include)
target_link_libraries(aero2_rt PUBLIC aero2_base aero2_hal aero2_controllers Threads::Threads PRIVATE aero2_warnings)
