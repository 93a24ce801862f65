add_library(aero2_sim STATIC src/plant_model.cpp src/plant_config.cpp src/can_plant_node.cpp)
# The 2-DOF configuration (docs/two-dof.md): its model and linearisation, and the simulated plant.
target_sources(aero2_sim PRIVATE src/two_dof_model.cpp src/two_dof_plant.cpp)
target_include_directories(aero2_sim PUBLIC include)
# aero2_can is the frame codec and links only; aero2_sim does not depend on aero2_hal.
target_link_libraries(aero2_sim PUBLIC aero2_base aero2_config aero2_can PRIVATE aero2_warnings)
