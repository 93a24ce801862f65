# The emulated libhil: a shared library exporting the HIL C functions the aero2 backend dlopen()s, backed by
# sim_backend's plant. Only its C functions are exported (hidden visibility, static archives' symbols
# excluded) so that it cannot clash with the copies of aero2_sim/aero2_config inside the process loading it.
#   libhil_emulated.so    everything, msg_get_error_messageA included
#   libhil_incomplete.so  lacks hil_watchdog_reload: the backend names a missing function
#   libhil_common.so      no msg_get_error_messageA of its own; depends on libquanser_common.so (emulated),
#                         which exports it, as in Quanser's SDK
#   libhil_nomsg.so       no msg_get_error_messageA anywhere: errors carry their numeric code only
add_library(quanser_common_emulated SHARED emulated_quanser_common.cpp)
set_target_properties(quanser_common_emulated PROPERTIES OUTPUT_NAME quanser_common CXX_VISIBILITY_PRESET hidden)
target_include_directories(quanser_common_emulated PRIVATE ${PROJECT_SOURCE_DIR}/hal/include)
target_link_libraries(quanser_common_emulated PRIVATE aero2_warnings)

foreach(variant IN ITEMS emulated incomplete common nomsg)
  add_library(hil_${variant} SHARED emulated_hil.cpp)
  set_target_properties(hil_${variant} PROPERTIES OUTPUT_NAME hil_${variant} CXX_VISIBILITY_PRESET hidden
                                                  VISIBILITY_INLINES_HIDDEN ON)
  target_include_directories(hil_${variant} PRIVATE ${PROJECT_SOURCE_DIR}/hal/include)
  target_link_libraries(hil_${variant} PRIVATE aero2_sim aero2_warnings)
  target_link_options(hil_${variant} PRIVATE -Wl,--exclude-libs,ALL -Wl,--no-undefined)
endforeach()
target_compile_definitions(hil_incomplete PRIVATE AERO2_HIL_EMU_OMIT_RELOAD)
target_compile_definitions(hil_common PRIVATE AERO2_HIL_EMU_OMIT_MSG)
# No symbol of it is used by libhil_common itself: --no-as-needed keeps the dependency (DT_NEEDED).
target_link_options(hil_common PRIVATE -Wl,--no-as-needed)
target_link_libraries(hil_common PRIVATE quanser_common_emulated)
target_compile_definitions(hil_nomsg PRIVATE AERO2_HIL_EMU_OMIT_MSG)
add_dependencies(aero2_tests hil_emulated hil_incomplete hil_common hil_nomsg)
