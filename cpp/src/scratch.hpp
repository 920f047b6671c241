// Per-thread scratch buffers: what lets a warm single-target solve run without touching the heap (a control
// loop's requirement; tests/test_solver.cpp counts operator new). Internal to the library.
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

namespace morphik {

// n values of T. Up to kInline values live in a fixed per-thread array (no heap, ever: a single target's
// stages fit), up to kKeep in a per-thread vector kept between calls (it grows once, then the calls of that size
// allocate nothing), and larger requests (big batches) get a vector of their own. Storage is per thread and per
// Tag: two Scratch objects alive at once on one thread must have different Tags, since they would share it.
template <class T, int Tag>
class Scratch {
 public:
  static constexpr std::size_t kInline = 512;
  static constexpr std::size_t kKeep = 1 << 14;

  explicit Scratch(std::size_t n) : n_(n) {
    if (n <= kInline) {
      thread_local T inline_store[kInline];
      p_ = inline_store;
    } else if (n <= kKeep) {
      thread_local std::vector<T> kept;
      if (kept.size() < n) kept.resize(n);
      p_ = kept.data();
    } else {
      own_.resize(n);
      p_ = own_.data();
    }
  }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;

  T* data() { return p_; }
  const T* data() const { return p_; }
  T* begin() { return p_; }
  T* end() { return p_ + n_; }
  const T* begin() const { return p_; }
  const T* end() const { return p_ + n_; }
  std::size_t size() const { return n_; }
  T& operator[](std::size_t i) { return p_[i]; }
  const T& operator[](std::size_t i) const { return p_[i]; }

 private:
  std::size_t n_;
  T* p_ = nullptr;
  std::vector<T> own_;
};

// Sorts idx[0, count) by key(i), ties by index: the order std::stable_sort gives, without its heap buffer.
template <class I, class Key>
void stable_order(I* idx, std::size_t count, Key key) {
  std::sort(idx, idx + count, [&](I a, I b) {
    const auto ka = key(a), kb = key(b);
    return ka < kb || (!(kb < ka) && a < b);
  });
}

}  // namespace morphik
