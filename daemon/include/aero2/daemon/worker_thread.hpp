// A named non-RT worker thread with a bounded stack. aero2d locks all its memory (mlockall with
// MCL_FUTURE), so every thread's stack is committed and locked in full: glibc's default of 8 MiB per thread
// would lock tens of MiB for threads that need a few KiB. Not real-time safe.
#pragma once

#include <pthread.h>
#include <sys/prctl.h>

#include <cstring>
#include <functional>
#include <stdexcept>
#include <string>
#include <utility>

#include "aero2/base/rt_thread.hpp"

namespace aero2::daemon {

class WorkerThread {
 public:
  WorkerThread() = default;
  WorkerThread(const WorkerThread&) = delete;
  WorkerThread& operator=(const WorkerThread&) = delete;
  ~WorkerThread() { join(); }

  // Starts body on a new thread named `name` (≤ 15 characters). Throws std::runtime_error on failure.
  void start(std::string name, std::function<void()> body,
             std::size_t stack_bytes = std::size_t{256} * 1024) {
    if (running_) throw std::logic_error("WorkerThread '" + name + "' already started");
    name_ = std::move(name);
    body_ = std::move(body);
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, stack_bytes);
    const int rc = pthread_create(&thread_, &attr, &WorkerThread::entry, this);
    pthread_attr_destroy(&attr);
    if (rc != 0) throw std::runtime_error("cannot start thread " + name_ + ": " + std::strerror(rc));
    running_ = true;
  }

  void join() {
    if (running_) {
      pthread_join(thread_, nullptr);
      running_ = false;
    }
  }

  bool running() const noexcept { return running_; }

  // Raises the thread to SCHED_FIFO priority 1 (below the loop thread) so that draining and exiting at
  // shutdown is not delayed by CPU load; ignored when not permitted.
  void boost() noexcept {
    if (running_) boost_thread(thread_);
  }
  static void boost_thread(pthread_t thread) noexcept { (void)base::try_set_fifo_priority(thread, 1); }

 private:
  static void* entry(void* self) {
    auto* t = static_cast<WorkerThread*>(self);
    base::name_thread(pthread_self(), t->name_);
    // Workers' timers may be late by 0.5 ms: the kernel can batch their wake-ups with others'.
    prctl(PR_SET_TIMERSLACK, 500'000UL, 0UL, 0UL, 0UL);
    t->body_();
    return nullptr;
  }

  pthread_t thread_{};
  bool running_ = false;
  std::string name_;
  std::function<void()> body_;
};

}  // namespace aero2::daemon
