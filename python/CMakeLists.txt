# The Python module `aero2` (docs/python.md): pybind11 bindings of the product's C++ (aero2._core) plus the
# pure-Python package. Built into build/python/aero2/ (PYTHONPATH=build/python), installed by cmake --install
# into the Debian interpreter's dist-packages layout. Debian packages only: pybind11-dev, python3-dev,
# python3-numpy (scripts/install-deps.sh).
#
# The interpreter is Debian's python3 (/usr/bin/python3) unless -DPython_EXECUTABLE=… says otherwise: a
# python3 earlier on PATH (pyenv, a venv) would build a module Debian's python cannot import.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python 3 REQUIRED COMPONENTS Interpreter Development.Module)
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.6 CONFIG REQUIRED)

set(AERO2_PYTHON_DIR ${CMAKE_BINARY_DIR}/python)
# NO_EXTRAS: no LTO of the static libraries it links (slow, and they are not built for it); hidden
# visibility is set here instead.
pybind11_add_module(aero2_python MODULE NO_EXTRAS src/module.cpp src/python_controller.cpp)
set_target_properties(aero2_python PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${AERO2_PYTHON_DIR}/aero2
                                              CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_link_libraries(aero2_python PRIVATE aero2_eval aero2_train aero2_system aero2_warnings)

# The pure-Python part, copied beside the extension so that build/python is an importable package.
set(AERO2_PYTHON_SOURCES aero2/__init__.py aero2/env.py aero2/external.py)
foreach(f IN LISTS AERO2_PYTHON_SOURCES)
  configure_file(${f} ${AERO2_PYTHON_DIR}/${f} COPYONLY)
endforeach()

# Debian's layout: /usr → lib/python3/dist-packages; any other prefix → lib/python3.X/dist-packages, which
# Debian's python3 searches under /usr/local (and PYTHONPATH elsewhere).
if(CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  set(AERO2_PYTHON_INSTALL_DIR_DEFAULT lib/python3/dist-packages)
else()
  set(AERO2_PYTHON_INSTALL_DIR_DEFAULT lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages)
endif()
set(AERO2_PYTHON_INSTALL_DIR ${AERO2_PYTHON_INSTALL_DIR_DEFAULT} CACHE STRING "Where `aero2` is installed")
install(TARGETS aero2_python LIBRARY DESTINATION ${AERO2_PYTHON_INSTALL_DIR}/aero2)
install(FILES ${AERO2_PYTHON_SOURCES} DESTINATION ${AERO2_PYTHON_INSTALL_DIR}/aero2)
# Installed with the interpreter the package depends on (Debian's python3 and python3-numpy), not whatever
# `python3` comes first on a user's PATH (a virtualenv without numpy; issue 25 item 4).
file(READ ${PROJECT_SOURCE_DIR}/scripts/aero2-import-sb3 AERO2_IMPORT_SB3)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/scripts/aero2-import-sb3)
string(REGEX REPLACE "^#![^\n]*" "#!/usr/bin/python3" AERO2_IMPORT_SB3 "${AERO2_IMPORT_SB3}")
file(WRITE ${CMAKE_BINARY_DIR}/installed/aero2-import-sb3 "${AERO2_IMPORT_SB3}")
install(PROGRAMS ${CMAKE_BINARY_DIR}/installed/aero2-import-sb3 DESTINATION ${CMAKE_INSTALL_BINDIR})

if(AERO2_BUILD_TESTS)
  # Python tests (tests/python/test_*.py, unittest, Debian's python3). They import aero2 from the build
  # tree: a module that is missing or fails to import fails the test, it is never skipped.
  file(GLOB AERO2_PYTHON_TESTS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/python/test_*.py)
  set(AERO2_PYTHON_TEST_ENV "PYTHONPATH=${AERO2_PYTHON_DIR};AERO2_SOURCE_DIR=${PROJECT_SOURCE_DIR};AERO2_BIN_DIR=${CMAKE_RUNTIME_OUTPUT_DIRECTORY};AERO2_PYTHON=${Python_EXECUTABLE}")
  # An AddressSanitizer build (`make sanitize`): the instrumented _core cannot load into Debian's
  # uninstrumented python3 unless the ASan runtime is the first library of the process, so the tests preload
  # it, and libstdc++ with it: python3 does not link libstdc++, so without it ASan finds no real __cxa_throw
  # to forward to and the first C++ exception aborts ("CHECK failed … real___cxa_throw", google/sanitizers
  # issue 934). Leak detection is off for these processes: at exit LeakSanitizer would report the interpreter's own
  # allocations (CPython frees little at exit), which are not ours; every other ASan/UBSan check stays on,
  # in _core and in the instrumented aero2 binaries the tests start (they inherit the environment). The
  # plain build's tests are unchanged.
  if(CMAKE_CXX_FLAGS MATCHES "-fsanitize=[^ ]*address")
    set(AERO2_ASAN_PRELOAD)
    foreach(lib libasan.so libstdc++.so)
      execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=${lib} OUTPUT_VARIABLE path
                      OUTPUT_STRIP_TRAILING_WHITESPACE)
      if(NOT IS_ABSOLUTE "${path}" OR NOT EXISTS "${path}")
        message(FATAL_ERROR "an ASan build, but ${CMAKE_CXX_COMPILER} -print-file-name=${lib} gave '${path}'")
      endif()
      list(APPEND AERO2_ASAN_PRELOAD ${path})
    endforeach()
    list(JOIN AERO2_ASAN_PRELOAD ":" AERO2_ASAN_PRELOAD)
    list(APPEND AERO2_PYTHON_TEST_ENV "LD_PRELOAD=${AERO2_ASAN_PRELOAD}" "ASAN_OPTIONS=detect_leaks=0:abort_on_error=1")
  endif()
  foreach(t IN LISTS AERO2_PYTHON_TESTS)
    get_filename_component(stem ${t} NAME_WE)
    add_test(NAME python.${stem} COMMAND ${Python_EXECUTABLE} -m unittest -v ${stem}
             WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}/tests/python)
    set_tests_properties(python.${stem} PROPERTIES TIMEOUT 600 ENVIRONMENT "${AERO2_PYTHON_TEST_ENV}")
  endforeach()
endif()
