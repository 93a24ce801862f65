# The programs' shared command-line conventions (cli/include/aero2/cli/cli.hpp) over CLI11.
find_package(CLI11 REQUIRED)
add_library(aero2_cli INTERFACE)
target_include_directories(aero2_cli INTERFACE include)
target_link_libraries(aero2_cli INTERFACE CLI11::CLI11 aero2_base)
target_compile_definitions(aero2_cli INTERFACE AERO2_VERSION="${PROJECT_VERSION}")
