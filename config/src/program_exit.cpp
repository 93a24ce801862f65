#include "aero2/config/program_exit.hpp"

#include <stdexcept>

#include "aero2/base/log.hpp"
#include "aero2/config/config_node.hpp"

namespace aero2::config {

namespace {

int failed(const std::exception& e, const ProgramExits& exits) {
  if (exits.failure_is_fault) {
    spdlog::critical("fault: {}", e.what());
  } else {
    spdlog::error("{}", e.what());
  }
  return exits.failure;
}

}  // namespace

int run_program(const std::function<int()>& body, const ProgramExits& exits) {
  try {
    return body();
  } catch (const ConfigError& e) {
    spdlog::error("{}", e.what());
    return exits.usage;
  } catch (const std::invalid_argument& e) {
    if (!exits.invalid_argument_is_usage) return failed(e, exits);
    spdlog::error("{}", e.what());
    return exits.usage;
  } catch (const std::exception& e) {
    return failed(e, exits);
  }
}

}  // namespace aero2::config
