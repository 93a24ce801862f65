# The PPO trainer (docs/ppo.md): batched MLPs, SB3's PPO, the vectorised environment on sim_backend.
add_library(aero2_train STATIC src/train_config.cpp src/pitch_env.cpp src/ppo_trainer.cpp src/ppo_checkpoint.cpp)
target_include_directories(aero2_train PUBLIC include)
target_link_libraries(aero2_train PUBLIC aero2_system aero2_controllers aero2_controllers_ppo aero2_rt aero2_sim aero2_config Eigen3::Eigen
                      Threads::Threads PRIVATE aero2_warnings)
# Nothing here reads errno; without it GCC can vectorise sqrt in Adam's element loop.
target_compile_options(aero2_train PRIVATE -fno-math-errno)

add_executable(aero2-train src/aero2_train_main.cpp)
target_link_libraries(aero2-train PRIVATE aero2_train aero2_eval aero2_cli aero2_warnings)
install(TARGETS aero2-train RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The update is minibatch GEMMs in float: AVX2/FMA make it about 2.3× faster than the x86-64 baseline. The
# trainer is a tool run where it is built, so its numeric library targets x86-64-v3 when the build machine has
# it (a copied binary on an older CPU refuses to start with a message instead of faulting). The policy bytes
# for a seed depend on this choice (FMA rounds differently); see docs/ppo.md.
option(AERO2_TRAIN_X86_64_V3 "Build the trainer's numeric code for x86-64-v3 (AVX2, FMA) if this machine has it" ON)
if(AERO2_TRAIN_X86_64_V3 AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  include(CheckCXXSourceRuns)
  set(CMAKE_REQUIRED_FLAGS "-march=x86-64-v3")
  check_cxx_source_runs(
    "int main() { __builtin_cpu_init(); return __builtin_cpu_supports(\"avx2\") && __builtin_cpu_supports(\"fma\") ? 0 : 1; }"
    AERO2_HOST_HAS_X86_64_V3)
  unset(CMAKE_REQUIRED_FLAGS)
  if(AERO2_HOST_HAS_X86_64_V3)
    target_compile_options(aero2_train PRIVATE -march=x86-64-v3)
    target_compile_definitions(aero2_train PUBLIC AERO2_TRAIN_X86_64_V3=1)
  endif()
endif()
