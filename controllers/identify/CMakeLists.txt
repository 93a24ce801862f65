# The identification experiment (docs/identification.md): its excitation plans and the `identify` controller.
add_library(aero2_controllers_identify STATIC src/excitation_plan.cpp src/identification_controller.cpp
    src/identify_plugin.cpp)
target_include_directories(aero2_controllers_identify PUBLIC include)
target_link_libraries(aero2_controllers_identify PUBLIC aero2_controllers PRIVATE aero2_warnings)
