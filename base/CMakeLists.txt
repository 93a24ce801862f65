# The ground floor every layer may use (docs/architecture.md "Layers"): the JSON depth guard for text from
# outside the process, the lock-free hand-offs between the RT thread and the rest (SPSC queue, latest-value
# mailbox, seqlock cell), the one RT-thread helper (priority, affinity, name, memory lock, explained
# refusals) and the one logger set-up (spdlog; the journal under systemd). No other aero2 library.
add_library(aero2_base STATIC src/json_depth.cpp src/rt_thread.cpp src/log.cpp)
target_include_directories(aero2_base PUBLIC include)
target_link_libraries(aero2_base PUBLIC spdlog::spdlog Threads::Threads PRIVATE aero2_warnings)
if(SYSTEMD_FOUND)
  # The journal sink (sd_journal_send); without libsystemd the log goes to stderr only.
  target_link_libraries(aero2_base PRIVATE PkgConfig::SYSTEMD)
  target_compile_definitions(aero2_base PRIVATE AERO2_HAVE_SYSTEMD=1)
endif()
