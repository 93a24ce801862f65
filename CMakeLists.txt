cmake_minimum_required(VERSION 3.25)
project(aero2 VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(AERO2_WERROR "Treat compiler warnings as errors" ON)
option(AERO2_BUILD_TESTS "Build the test suite" ON)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

include(GNUInstallDirs)

# Every dependency is a Debian 12 package (scripts/install-deps.sh installs them).
find_package(PkgConfig REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)
find_package(LAPACK REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
pkg_check_modules(SYSTEMD IMPORTED_TARGET libsystemd)
find_library(SLICOT_LIBRARY NAMES slicot REQUIRED)

# Warnings apply to our own targets only.
add_library(aero2_warnings INTERFACE)
target_compile_options(aero2_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                                                -Wold-style-cast -Wcast-align -Woverloaded-virtual
                                                -Wnull-dereference -Wdouble-promotion -Wformat=2)
if(AERO2_WERROR)
  target_compile_options(aero2_warnings INTERFACE -Werror)
endif()

add_subdirectory(cli)
add_subdirectory(config)
add_subdirectory(sim_backend)
add_subdirectory(hal)
add_subdirectory(controllers)
add_subdirectory(rt)
add_subdirectory(eval)
add_subdirectory(train)
add_subdirectory(daemon)
add_subdirectory(systemd)

if(AERO2_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

install(DIRECTORY configs/ DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/aero2 FILES_MATCHING PATTERN "*.yaml")
