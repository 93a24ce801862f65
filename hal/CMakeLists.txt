# The backends (sim, aero2 over Quanser's libhil, can) behind hal::Backend; the CAN framing and links are can/.
add_library(aero2_hal STATIC src/backend.cpp src/sim_backend.cpp src/aero2_backend.cpp src/aero2_hil_library.cpp
                             src/aero2_params.cpp src/aero2_usb_monitor.cpp src/can_backend.cpp src/can_config.cpp)
target_include_directories(aero2_hal PUBLIC include)
target_link_libraries(aero2_hal PUBLIC aero2_config aero2_sim aero2_can PRIVATE aero2_base aero2_warnings PkgConfig::LIBUSB
                      ${CMAKE_DL_LIBS})
