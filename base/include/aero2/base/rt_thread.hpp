// The one place where a thread asks the kernel for real-time treatment: a name, SCHED_FIFO or SCHED_OTHER, a
// CPU (or every CPU but one), and locked memory, each refusal explained on one line — what was refused, the
// kernel's reason, and what to change (the unit's LimitRTPRIO=, LimitMEMLOCK=, a capability, a cgroup
// budget).
//
// Each call acts on `thread` (pthread_self() for the calling one) and returns nullopt when done, or the
// refusal. Not real-time safe (syscalls; an explanation reads /proc and allocates): call before the thread's
// loop starts, never from inside it. The try_* forms are quiet (noexcept, no explanation) for callers that go
// on the same way whatever the outcome.
#pragma once

#include <pthread.h>

#include <optional>
#include <string>
#include <string_view>

namespace aero2::base {

// What top -H, ps -L and the journal show; longer names than 15 characters are cut.
void name_thread(pthread_t thread, std::string_view name) noexcept;

// SCHED_FIFO at `priority` (1..99).
std::optional<std::string> set_fifo_priority(pthread_t thread, int priority);
bool try_set_fifo_priority(pthread_t thread, int priority) noexcept;
// Back to SCHED_OTHER (time-shared): e.g. a helper thread created by a SCHED_FIFO thread inherits its policy.
void set_time_shared(pthread_t thread) noexcept;

// Runs only on `cpu`.
std::optional<std::string> pin_to_cpu(pthread_t thread, int cpu);
// Runs on every online CPU but `cpu` (the loop's), so that the process's other threads leave it to the loop.
// Nothing to do (nullopt) with fewer than two CPUs online or a `cpu` that is not online: pin_to_cpu() on the
// loop thread reports that one.
std::optional<std::string> keep_off_cpu(pthread_t thread, int cpu);

// mlockall(MCL_CURRENT | MCL_FUTURE) for the whole process.
std::optional<std::string> lock_all_memory();

}  // namespace aero2::base
