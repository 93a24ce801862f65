find_package(nlohmann_json 3 REQUIRED)

# The controllers' core (docs/controllers.md): the controller interface and the plug-in type (plugin.hpp,
# loop_facts.hpp), the linear design, LQI and fast tracking. The leaves below link down to it and sit side by
# side: the MPC on Ipopt (mpc/), the PPO runtime (ppo/), a controller in another process (external/), the
# identification experiment (identify/) and the preview tracker (preview/, Ipopt for its plan).
add_library(aero2_controllers STATIC src/linear_design.cpp src/lqi_controller.cpp src/fast_tracking_controller.cpp
                                     src/lqi_plugin.cpp src/fast_plugin.cpp src/mumps_lock.cpp)
# The 2-DOF configuration's MIMO LQI (docs/two-dof.md).
target_sources(aero2_controllers PRIVATE src/two_dof_lqi.cpp)
target_include_directories(aero2_controllers PUBLIC include)
target_link_libraries(aero2_controllers PUBLIC aero2_base aero2_config aero2_sim Eigen3::Eigen
                      PRIVATE aero2_warnings ${SLICOT_LIBRARY} LAPACK::LAPACK gfortran)

# aero2_controller(NAME [FOLDER DIR] [EXAMPLE]): registers controller NAME, whose library defines
# `aero2::ctl::ControllerPlugin NAME_plugin()` (plugin.hpp). With FOLDER, DIR (below this folder) is built
# first and its library is aero2_controllers_DIR; without it NAME lives in the core. EXAMPLE: only when
# AERO2_EXAMPLE_CONTROLLERS is on. system/CMakeLists.txt generates the built-in registration from these lines
# in their order (no static self-registration, which the linker would drop from a static library).
option(AERO2_EXAMPLE_CONTROLLERS "Build and register the worked-example controllers (controllers/pid)" ON)
function(aero2_controller name)
  cmake_parse_arguments(ARG "EXAMPLE" "FOLDER" "" ${ARGN})
  if(ARG_EXAMPLE AND NOT AERO2_EXAMPLE_CONTROLLERS)
    return()
  endif()
  set(library aero2_controllers)
  if(ARG_FOLDER)
    get_property(built GLOBAL PROPERTY AERO2_CONTROLLER_FOLDERS)
    if(NOT ARG_FOLDER IN_LIST built)
      add_subdirectory(${ARG_FOLDER})
      set_property(GLOBAL APPEND PROPERTY AERO2_CONTROLLER_FOLDERS ${ARG_FOLDER})
    endif()
    set(library aero2_controllers_${ARG_FOLDER})
  endif()
  set_property(GLOBAL APPEND PROPERTY AERO2_CONTROLLER_PLUGINS "${name}")
  set_property(GLOBAL APPEND PROPERTY AERO2_CONTROLLER_LIBRARIES "${library}")
endfunction()

# The registered controllers, one line each, in the order of the paper's Table I and then the ones beyond it.
aero2_controller(lqi)
aero2_controller(mpc FOLDER mpc)
aero2_controller(ppo FOLDER ppo)
aero2_controller(fast)
aero2_controller(preview FOLDER preview)
aero2_controller(external FOLDER external)
aero2_controller(identify FOLDER identify)
aero2_controller(pid FOLDER pid EXAMPLE)
