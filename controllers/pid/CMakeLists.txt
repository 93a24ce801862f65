# The worked example of docs/controllers.md "Adding a controller": a PID with gravity feed-forward
# (README.md). Registered by its line in controllers/CMakeLists.txt.
add_library(aero2_controllers_pid STATIC src/pid_plugin.cpp)
target_link_libraries(aero2_controllers_pid PUBLIC aero2_controllers PRIVATE aero2_warnings)
