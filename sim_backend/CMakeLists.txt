add_library(aero2_sim STATIC src/plant_model.cpp src/plant_config.cpp src/can_plant_node.cpp)
target_include_directories(aero2_sim PUBLIC include)
# aero2_can (hal/) is the frame codec and links only; aero2_sim does not depend on aero2_hal.
target_link_libraries(aero2_sim PUBLIC aero2_config aero2_can PRIVATE aero2_warnings)

# The simulated plant as a CAN node (docs/can.md). It reads the same configuration file as aero2d.
add_executable(aero2-plant src/aero2_plant_main.cpp)
install(TARGETS aero2-plant RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
target_link_libraries(aero2-plant PRIVATE aero2_sim aero2_system aero2_cli Threads::Threads aero2_warnings)
