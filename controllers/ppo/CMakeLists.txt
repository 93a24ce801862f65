# The PPO runtime (paper §III-C): safetensors reader/writer, the frozen policy, its observation and the
# controller.
add_library(aero2_controllers_ppo STATIC src/safetensors.cpp src/ppo_observation.cpp src/ppo_policy.cpp
                                         src/ppo_controller.cpp
    src/ppo_plugin.cpp)
target_include_directories(aero2_controllers_ppo PUBLIC include)
target_link_libraries(aero2_controllers_ppo PUBLIC aero2_controllers
                      PRIVATE aero2_warnings nlohmann_json::nlohmann_json)
