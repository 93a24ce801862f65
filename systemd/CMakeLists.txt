# systemd unit, udev rule and system user of aero2d (docs/daemon.md). Paths are relative to the install
# prefix so that `cmake --install build --prefix /usr` places them where systemd and udev look, and DESTDIR
# staging works.
set(AERO2_USB_VENDOR_ID "VVVV" CACHE STRING "USB vendor id of the Aero 2 (4 hex digits, from lsusb)")
set(AERO2_USB_PRODUCT_ID "PPPP" CACHE STRING "USB product id of the Aero 2 (4 hex digits, from lsusb)")
set(AERO2_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING "systemd unit folder, relative to the prefix")
set(AERO2_UDEV_RULES_DIR "lib/udev/rules.d" CACHE STRING "udev rules folder, relative to the prefix")
set(AERO2_SYSUSERS_DIR "lib/sysusers.d" CACHE STRING "sysusers.d folder, relative to the prefix")
set(AERO2_CONFIG_FILE "${CMAKE_INSTALL_FULL_SYSCONFDIR}/aero2/sim.yaml" CACHE STRING
    "configuration file the unit starts aero2d with")

if(AERO2_USB_VENDOR_ID STREQUAL "VVVV" OR AERO2_USB_PRODUCT_ID STREQUAL "PPPP")
  message(STATUS "aero2: udev rule built with placeholder USB ids (set AERO2_USB_VENDOR_ID/AERO2_USB_PRODUCT_ID)")
endif()

configure_file(aero2d.service.in ${CMAKE_CURRENT_BINARY_DIR}/aero2d.service @ONLY)
configure_file(99-aero2.rules.in ${CMAKE_CURRENT_BINARY_DIR}/99-aero2.rules @ONLY)

install(FILES ${CMAKE_CURRENT_BINARY_DIR}/aero2d.service DESTINATION ${AERO2_SYSTEMD_UNIT_DIR})
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/99-aero2.rules DESTINATION ${AERO2_UDEV_RULES_DIR})
install(FILES aero2.sysusers.conf DESTINATION ${AERO2_SYSUSERS_DIR} RENAME aero2.conf)
