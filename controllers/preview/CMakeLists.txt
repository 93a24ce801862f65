# The preview tracker (docs/preview.md): plans the preview-optimal trajectory of a known reference by direct
# transcription on Ipopt, and follows it with `fast`'s feedback. Ipopt stays inside: the public headers
# (preview_plan.hpp, preview_tracking_controller.hpp) do not include it. Registered by its line in
# controllers/CMakeLists.txt.
add_library(aero2_controllers_preview STATIC src/preview_plan.cpp src/preview_tracking_controller.cpp
                                             src/preview_plugin.cpp)
target_include_directories(aero2_controllers_preview PUBLIC include)
target_link_libraries(aero2_controllers_preview PUBLIC aero2_controllers
                      PRIVATE aero2_warnings PkgConfig::IPOPT)
