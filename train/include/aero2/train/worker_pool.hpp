// A fixed set of threads that run one job together (the calling thread is worker 0), and a reusable barrier
// for the workers of a job. Waiting spins briefly (a minibatch phase lasts tens of microseconds, less than a
// futex round trip) and then sleeps on the atomic (C++20 wait/notify, a futex on Linux), so on a loaded
// machine a waiting thread gives its core to the partner it waits for instead of competing with it.
// Which worker does what is fixed by the job (worker index), so results never depend on timing.
// Not real-time code: this is the trainer's.
#pragma once

#include <atomic>
#include <cstdint>
#include <exception>
#include <functional>
#include <thread>
#include <vector>

namespace aero2::train {

inline constexpr unsigned kSpinsBeforeSleep = 2000;  // ≈ 50 µs of pause instructions

inline void cpu_relax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#endif
}

// Waits until `value` differs from `old`: spin, then sleep. `sleepers` counts threads asleep on it, so the
// waker only pays for a notify when someone sleeps (all accesses seq_cst: a waker either sees the sleeper or
// the sleeper sees the new value).
inline void wait_for_change(std::atomic<unsigned>& value, unsigned old, std::atomic<unsigned>& sleepers) {
  for (unsigned i = 0; i < kSpinsBeforeSleep; ++i) {
    if (value.load() != old) return;
    cpu_relax();
  }
  sleepers.fetch_add(1);
  while (value.load() == old) value.wait(old);
  sleepers.fetch_sub(1);
}

inline void wake(std::atomic<unsigned>& value, std::atomic<unsigned>& sleepers) {
  if (sleepers.load() != 0) value.notify_all();
}

class SpinBarrier {
 public:
  explicit SpinBarrier(unsigned parties) : parties_(parties) {}
  void arrive_and_wait() {
    if (parties_ <= 1) return;
    const unsigned gen = generation_.load();
    if (arrived_.fetch_add(1) + 1 == parties_) {
      arrived_.store(0);
      generation_.fetch_add(1);
      wake(generation_, sleepers_);
      return;
    }
    wait_for_change(generation_, gen, sleepers_);
  }

 private:
  const unsigned parties_;
  std::atomic<unsigned> arrived_{0};
  std::atomic<unsigned> generation_{0};
  std::atomic<unsigned> sleepers_{0};
};

class WorkerPool {
 public:
  explicit WorkerPool(unsigned threads) : size_(threads < 1 ? 1 : threads) {
    for (unsigned i = 1; i < size_; ++i) threads_.emplace_back([this, i] { worker_loop(i); });
  }
  ~WorkerPool() {
    stop_.store(true);
    generation_.fetch_add(1);
    generation_.notify_all();
    for (auto& t : threads_) t.join();
  }
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  unsigned size() const { return size_; }

  // Runs job(worker) on every worker and returns when all are done; rethrows the first exception.
  void run(const std::function<void(unsigned)>& job) {
    job_ = &job;
    error_ = nullptr;
    error_set_.store(false);
    pending_.store(size_ - 1);
    generation_.fetch_add(1);
    wake(generation_, job_sleepers_);
    try {
      job(0);
    } catch (...) {
      record_error();
    }
    for (unsigned p = pending_.load(); p != 0; p = pending_.load())
      wait_for_change(pending_, p, done_sleepers_);
    job_ = nullptr;
    if (error_) std::rethrow_exception(error_);
  }

 private:
  void record_error() {
    bool expected = false;
    if (error_set_.compare_exchange_strong(expected, true)) error_ = std::current_exception();
  }
  void worker_loop(unsigned index) {
    unsigned seen = 0;
    for (;;) {
      wait_for_change(generation_, seen, job_sleepers_);
      seen = generation_.load();
      if (stop_.load()) return;
      try {
        (*job_)(index);
      } catch (...) {
        record_error();
      }
      pending_.fetch_sub(1);
      wake(pending_, done_sleepers_);
    }
  }

  const unsigned size_;
  std::vector<std::thread> threads_;
  const std::function<void(unsigned)>* job_ = nullptr;
  std::exception_ptr error_;
  std::atomic<bool> error_set_{false};
  std::atomic<unsigned> generation_{0};
  std::atomic<unsigned> pending_{0};
  std::atomic<unsigned> job_sleepers_{0};
  std::atomic<unsigned> done_sleepers_{0};
  std::atomic<bool> stop_{false};
};

}  // namespace aero2::train
