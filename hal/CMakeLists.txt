# The CAN frame map, codec and links (SocketCAN, AF_UNIX seqpacket): only the C++ standard library and the
# Linux headers, so that both the HAL's can backend and sim_backend's plant node (aero2-plant) can link it
# without the simulated plant depending on the HAL.
add_library(aero2_can STATIC src/can_frame_map.cpp src/can_link.cpp src/can_socketcan_link.cpp)
target_include_directories(aero2_can PUBLIC include)
target_link_libraries(aero2_can PRIVATE aero2_warnings)

add_library(aero2_hal STATIC src/backend.cpp src/sim_backend.cpp src/aero2_backend.cpp src/aero2_hil_library.cpp
                             src/aero2_params.cpp src/aero2_usb_monitor.cpp src/can_backend.cpp src/can_config.cpp)
target_include_directories(aero2_hal PUBLIC include)
target_link_libraries(aero2_hal PUBLIC aero2_sim aero2_can PRIVATE aero2_warnings PkgConfig::LIBUSB ${CMAKE_DL_LIBS})
