# The ground floor every layer may use (docs/architecture.md "Layers"): the JSON depth guard for text from
# outside the process, the lock-free hand-offs between the RT thread and the rest (SPSC queue, latest-value
# mailbox, seqlock cell). No aero2 dependency.
add_library(aero2_base STATIC src/json_depth.cpp)
target_include_directories(aero2_base PUBLIC include)
target_link_libraries(aero2_base PUBLIC Threads::Threads PRIVATE aero2_warnings)
