# aero2-plant, the simulated plant as a CAN node (docs/can.md). It reads the same configuration file as aero2d.
add_executable(aero2-plant src/aero2_plant_main.cpp)
target_link_libraries(aero2-plant PRIVATE aero2_sim aero2_system aero2_cli Threads::Threads aero2_warnings)
install(TARGETS aero2-plant RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
