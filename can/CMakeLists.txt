# The HAL's CAN part (docs/can.md): the frame map and codec, the links (SocketCAN, AF_UNIX seqpacket) and the
# plain `can:` parameters. Only the C++ standard library and the Linux headers, so that both the HAL's can
# backend and sim_backend's plant node link it without the simulated plant depending on the HAL.
add_library(aero2_can STATIC src/can_frame_map.cpp src/can_link.cpp src/can_socketcan_link.cpp)
target_include_directories(aero2_can PUBLIC include)
target_link_libraries(aero2_can PRIVATE aero2_warnings)
