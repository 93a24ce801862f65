add_library(aero2_sim STATIC src/plant_model.cpp src/plant_config.cpp)
target_include_directories(aero2_sim PUBLIC include)
target_link_libraries(aero2_sim PUBLIC aero2_config PRIVATE aero2_warnings)
