#include "morphik/parallel.hpp"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

namespace morphik {

namespace {

int g_threads = std::max(1u, std::thread::hardware_concurrency());

constexpr auto kSpin = std::chrono::microseconds(300);  // how long idle workers poll before sleeping

class Pool {
 public:
  explicit Pool(int workers) {
    for (int t = 0; t < workers; ++t) std::thread([this] { work(); }).detach();
  }

  bool run(long chunks, int threads, const std::function<void(long)>& task) {
    std::unique_lock<std::mutex> busy(submit_, std::try_to_lock);
    if (!busy.owns_lock()) return false;
    {
      std::lock_guard<std::mutex> g(m_);
      task_ = &task;
      chunks_ = chunks;
      next_.store(0);
      done_.store(0);
      helpers_ = threads - 1;
      generation_.fetch_add(1, std::memory_order_release);
    }
    cv_.notify_all();
    drain();
    while (done_.load(std::memory_order_acquire) < chunks) std::this_thread::yield();
    {  // no late helper joins this job; the ones that did have left it before the next job may start
      std::lock_guard<std::mutex> g(m_);
      helpers_ = 0;
    }
    while (active_.load(std::memory_order_acquire) > 0) std::this_thread::yield();
    return true;
  }

 private:
  void drain() {
    for (long c; (c = next_.fetch_add(1)) < chunks_;) {
      (*task_)(c);
      done_.fetch_add(1, std::memory_order_release);
    }
  }

  void work() {
    unsigned long seen = generation_.load();
    for (;;) {
      const auto until = std::chrono::steady_clock::now() + kSpin;
      while (generation_.load(std::memory_order_acquire) == seen && std::chrono::steady_clock::now() < until)
        std::this_thread::yield();
      if (generation_.load(std::memory_order_acquire) == seen) {
        std::unique_lock<std::mutex> lk(m_);
        cv_.wait(lk, [&] { return generation_.load() != seen; });
      }
      std::unique_lock<std::mutex> lk(m_);
      seen = generation_.load();
      if (helpers_ <= 0) continue;  // the job asked for fewer threads
      --helpers_;
      active_.fetch_add(1);
      lk.unlock();
      drain();
      active_.fetch_sub(1, std::memory_order_release);
    }
  }

  std::mutex submit_, m_;
  std::condition_variable cv_;
  std::atomic<unsigned long> generation_{0};
  std::atomic<long> next_{0}, done_{0};
  std::atomic<int> active_{0};
  const std::function<void(long)>* task_ = nullptr;
  long chunks_ = 0;
  int helpers_ = 0;
};

// Never destroyed: detached workers may still wait on it at exit. Rebuilt after a fork (threads do not survive).
Pool* g_pool = nullptr;
pid_t g_pool_pid = 0;
int g_pool_size = 0;
std::mutex g_pool_mutex;

Pool* pool_for(int threads) {
  std::lock_guard<std::mutex> g(g_pool_mutex);
  if (g_pool == nullptr || g_pool_pid != getpid() || g_pool_size < threads - 1) {
    g_pool = new Pool(threads - 1);
    g_pool_pid = getpid();
    g_pool_size = threads - 1;
  }
  return g_pool;
}

}  // namespace

int num_threads() { return g_threads; }
void set_num_threads(int n) { g_threads = std::max(1, n); }

namespace detail {
bool pool_run(long chunks, int threads, const std::function<void(long)>& task) {
  return pool_for(threads)->run(chunks, threads, task);
}
}  // namespace detail

}  // namespace morphik
