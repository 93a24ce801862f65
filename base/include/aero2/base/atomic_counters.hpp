// Counters that one thread (often the RT thread) writes and any thread reads for status and metrics: one
// lock-free std::atomic per field of a plain struct, and snapshot() copies them into that struct. The
// fields are named once, as member pointers of the plain struct:
//
//   struct Stats { std::uint64_t sent = 0; std::int64_t max_age_ns = 0; };
//   base::AtomicCounters<Stats, &Stats::sent, &Stats::max_age_ns> counters_;
//   counters_.add(&Stats::sent);                  // RT-safe: one relaxed fetch_add
//   counters_.raise_max(&Stats::max_age_ns, age);  // RT-safe: a relaxed compare-exchange loop
//   Stats s = counters_.snapshot();               // any thread
//
// Real-time rules: every operation is wait-free or lock-free on the platform's lock-free atomics (checked
// below), allocates nothing, and is noexcept. The default order is relaxed (counters order nothing); a caller
// that publishes with them (a release store read with an acquire snapshot) passes the order. A snapshot reads
// the fields one after the other: it is not one instant, which status and metrics do not need.
#pragma once

#include <atomic>
#include <cstddef>
#include <tuple>
#include <type_traits>
#include <utility>

namespace aero2::base {

namespace detail {
template <class M>
struct member_of;
template <class C, class T>
struct member_of<T C::*> {
  using owner = C;
  using type = T;
};
}  // namespace detail

template <class Plain, auto... Fields>
class AtomicCounters {
  static_assert(sizeof...(Fields) > 0, "name at least one field");
  static_assert((std::is_same_v<typename detail::member_of<decltype(Fields)>::owner, Plain> && ...),
                "every field is a member of Plain");
  static_assert((std::atomic<typename detail::member_of<decltype(Fields)>::type>::is_always_lock_free && ...),
                "every field's atomic is lock-free (RT-safe)");

 public:
  AtomicCounters() noexcept { reset(); }
  AtomicCounters(const AtomicCounters&) = delete;
  AtomicCounters& operator=(const AtomicCounters&) = delete;

  template <class T>
  void add(T Plain::*field, std::type_identity_t<T> n = T{1},
           std::memory_order order = std::memory_order_relaxed) noexcept {
    on(field, [&](auto& a) { a.fetch_add(n, order); });
  }
  // For a field with one writing thread: a load and a store, no locked read-modify-write (the RT thread's
  // cheapest count). Two writers would lose counts.
  template <class T>
  void add_single_writer(T Plain::*field, std::type_identity_t<T> n = T{1}) noexcept {
    on(field, [&](auto& a) { a.store(a.load(std::memory_order_relaxed) + n, std::memory_order_relaxed); });
  }
  template <class T>
  void subtract(T Plain::*field, std::type_identity_t<T> n = T{1},
                std::memory_order order = std::memory_order_relaxed) noexcept {
    on(field, [&](auto& a) { a.fetch_sub(n, order); });
  }
  template <class T>
  void store(T Plain::*field, std::type_identity_t<T> value,
             std::memory_order order = std::memory_order_relaxed) noexcept {
    on(field, [&](auto& a) { a.store(value, order); });
  }
  // Raises the field to value when value is larger (a running maximum).
  template <class T>
  void raise_max(T Plain::*field, std::type_identity_t<T> value) noexcept {
    on(field, [&](auto& a) {
      T seen = a.load(std::memory_order_relaxed);
      while (value > seen && !a.compare_exchange_weak(seen, value, std::memory_order_relaxed)) {
      }
    });
  }
  template <class T>
  T load(T Plain::*field, std::memory_order order = std::memory_order_relaxed) const noexcept {
    T out{};
    on(field, [&](const auto& a) { out = a.load(order); });
    return out;
  }

  // Every field's current value, in a Plain (fields not named keep Plain's defaults).
  Plain snapshot(std::memory_order order = std::memory_order_relaxed) const noexcept {
    Plain p{};
    copy_out(p, order, std::index_sequence_for<decltype(Fields)...>{});
    return p;
  }
  // Every field back to Plain's default value.
  void reset(std::memory_order order = std::memory_order_relaxed) noexcept {
    const Plain defaults{};
    reset_to(defaults, order, std::index_sequence_for<decltype(Fields)...>{});
  }

 private:
  using Atoms = std::tuple<std::atomic<typename detail::member_of<decltype(Fields)>::type>...>;

  // Calls fn with the atomic of `field` (a field not named is a programming error: nothing happens). With a
  // constant field the compiler folds the search away.
  template <class T, class Fn>
  void on(T Plain::*field, Fn&& fn) noexcept {
    visit(*this, field, fn, std::index_sequence_for<decltype(Fields)...>{});
  }
  template <class T, class Fn>
  void on(T Plain::*field, Fn&& fn) const noexcept {
    visit(*this, field, fn, std::index_sequence_for<decltype(Fields)...>{});
  }
  template <class Self, class T, class Fn, std::size_t... I>
  static void visit(Self& self, T Plain::*field, Fn& fn, std::index_sequence<I...>) noexcept {
    (void)(visit_one<I>(self, field, fn) || ...);
  }
  // fn is instantiated only for the fields of type T.
  template <std::size_t I, class Self, class T, class Fn>
  static bool visit_one(Self& self, T Plain::*field, Fn& fn) noexcept {
    constexpr auto candidate = std::get<I>(std::tuple{Fields...});
    if constexpr (std::is_same_v<std::remove_const_t<decltype(candidate)>, T Plain::*>) {
      if (candidate == field) {
        fn(std::get<I>(self.atoms_));
        return true;
      }
    }
    return false;
  }
  template <std::size_t... I>
  void copy_out(Plain& p, std::memory_order order, std::index_sequence<I...>) const noexcept {
    ((p.*Fields = std::get<I>(atoms_).load(order)), ...);
  }
  template <std::size_t... I>
  void reset_to(const Plain& d, std::memory_order order, std::index_sequence<I...>) noexcept {
    (std::get<I>(atoms_).store(d.*Fields, order), ...);
  }

  Atoms atoms_;
};

}  // namespace aero2::base
