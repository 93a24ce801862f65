add_library(aero2_controllers STATIC src/linear_design.cpp src/lqi_controller.cpp)
target_include_directories(aero2_controllers PUBLIC include)
target_link_libraries(aero2_controllers PUBLIC aero2_config aero2_sim Eigen3::Eigen
                      PRIVATE aero2_warnings ${SLICOT_LIBRARY} LAPACK::LAPACK gfortran)
