add_library(aero2_hal STATIC src/backend.cpp src/sim_backend.cpp)
target_include_directories(aero2_hal PUBLIC include)
target_link_libraries(aero2_hal PUBLIC aero2_sim PRIVATE aero2_warnings)
