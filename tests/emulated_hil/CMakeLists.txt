# The emulated libhil: a shared library exporting the HIL C functions the aero2 backend dlopen()s, backed by
# sim_backend's plant. Only its C functions are exported (hidden visibility, static archives' symbols
# excluded) so that it cannot clash with the copies of aero2_sim/aero2_config inside the process loading it.
foreach(variant IN ITEMS emulated incomplete)
  add_library(hil_${variant} SHARED emulated_hil.cpp)
  set_target_properties(hil_${variant} PROPERTIES OUTPUT_NAME hil_${variant} CXX_VISIBILITY_PRESET hidden
                                                  VISIBILITY_INLINES_HIDDEN ON)
  target_include_directories(hil_${variant} PRIVATE ${PROJECT_SOURCE_DIR}/hal/include)
  target_link_libraries(hil_${variant} PRIVATE aero2_sim aero2_warnings)
  target_link_options(hil_${variant} PRIVATE -Wl,--exclude-libs,ALL -Wl,--no-undefined)
endforeach()
# libhil_incomplete.so lacks hil_watchdog_reload: the test that the backend names a missing function.
target_compile_definitions(hil_incomplete PRIVATE AERO2_HIL_EMU_OMIT_RELOAD)
add_dependencies(aero2_tests hil_emulated hil_incomplete)
