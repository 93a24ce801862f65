# aero2-sweep: parameter studies over the evaluation (docs/sweeps.md). The library holds the sweep file's
# expansion into variant configs, the task runner (aero2-eval as a subprocess), the Slurm script writer and the
# merge (table + figures); the program is its command line.
find_package(nlohmann_json 3 REQUIRED)

add_library(aero2_sweep STATIC src/plan.cpp src/runner.cpp src/slurm.cpp src/merge.cpp src/figures.cpp)
target_include_directories(aero2_sweep PUBLIC include)
# The figures draw through eval's PLplot front-end (eval/include/aero2/eval/plot.hpp).
target_link_libraries(aero2_sweep PUBLIC aero2_system PRIVATE aero2_eval aero2_warnings nlohmann_json::nlohmann_json)

add_executable(aero2-sweep src/aero2_sweep_main.cpp)
target_link_libraries(aero2-sweep PRIVATE aero2_sweep aero2_cli aero2_warnings)
# Every task runs aero2-eval (and, in a training sweep, aero2-train), found beside aero2-sweep.
add_dependencies(aero2-sweep aero2-eval aero2-train)
install(TARGETS aero2-sweep RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
