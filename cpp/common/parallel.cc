// Thread pool behind ParallelFor: N-1 workers plus the calling thread pull chunk indices from one
// atomic counter; one job at a time, contended calls run inline.
#include "cpp/common/parallel.h"

#include <pthread.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdlib>
#include <exception>
#include <memory>
#include <mutex>
#include <new>
#include <thread>
#include <vector>

namespace hiroc {
namespace {

// set on pool workers and on a caller while it drains its own job: nested calls run inline
thread_local bool tls_in_pool = false;

class ThreadPool {
 public:
  explicit ThreadPool(int num_threads) {
    try {
      for (int i = 1; i < num_threads; ++i) workers_.emplace_back([this] { WorkerLoop(); });
    } catch (...) {  // could not start a thread: stop the ones that did start
      Stop();
      throw;
    }
  }
  ~ThreadPool() { Stop(); }
  int num_threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Returns false, doing nothing, if another job holds the pool.
  bool TryRun(int64_t num_chunks, const std::function<void(int64_t)>& chunk_fn) {
    std::unique_lock<std::mutex> run_lock(run_mu_, std::try_to_lock);
    if (!run_lock.owns_lock()) return false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      job_ = &chunk_fn;
      num_chunks_ = num_chunks;
      next_.store(0);
      pending_ = static_cast<int>(workers_.size());
      error_ = nullptr;
      ++generation_;
    }
    wake_.notify_all();
    tls_in_pool = true;
    Drain(chunk_fn);
    tls_in_pool = false;
    std::unique_lock<std::mutex> lock(mu_);
    done_.wait(lock, [this] { return pending_ == 0; });
    job_ = nullptr;
    if (error_) std::rethrow_exception(error_);
    return true;
  }

 private:
  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    wake_.notify_all();
    for (auto& w : workers_) w.join();
  }

  void Drain(const std::function<void(int64_t)>& fn) {
    for (int64_t c = next_.fetch_add(1); c < num_chunks_; c = next_.fetch_add(1)) {
      try {
        fn(c);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu_);
        if (!error_) error_ = std::current_exception();
      }
    }
  }

  void WorkerLoop() {
    tls_in_pool = true;
    uint64_t seen = 0;
    for (;;) {
      const std::function<void(int64_t)>* job;
      {
        std::unique_lock<std::mutex> lock(mu_);
        wake_.wait(lock, [&] { return stop_ || generation_ != seen; });
        if (stop_) return;
        seen = generation_;
        job = job_;
      }
      Drain(*job);
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (--pending_ == 0) done_.notify_one();
      }
    }
  }

  std::vector<std::thread> workers_;
  std::mutex run_mu_;  // held for the whole of one job
  std::mutex mu_;
  std::condition_variable wake_, done_;
  const std::function<void(int64_t)>* job_ = nullptr;
  std::atomic<int64_t> next_{0};
  int64_t num_chunks_ = 0;
  int pending_ = 0;
  uint64_t generation_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
};

int DefaultThreads() {
  if (const char* env = std::getenv("HIROC_NUM_THREADS")) {
    const int n = std::atoi(env);
    if (n >= 1) return n;
  }
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

constexpr int kMaxThreads = 1024;

std::mutex g_pool_mu;
std::shared_ptr<ThreadPool> g_pool;

// A forked child (DataLoader workers, multiprocessing) inherits the pool but not its threads:
// forget it there, without running its destructor, and build a fresh one on first use.
void ForgetPoolInChild() {
  new (&g_pool_mu) std::mutex();
  new (&g_pool) std::shared_ptr<ThreadPool>();
}

std::shared_ptr<ThreadPool> Pool() {
  static const bool registered = pthread_atfork(nullptr, nullptr, ForgetPoolInChild) == 0;
  (void)registered;
  std::lock_guard<std::mutex> lock(g_pool_mu);
  if (!g_pool) g_pool = std::make_shared<ThreadPool>(DefaultThreads());
  return g_pool;
}

}  // namespace

int GetNumThreads() { return Pool()->num_threads(); }

void SetNumThreads(int n) {
  Pool();  // registers the fork handler
  auto pool = std::make_shared<ThreadPool>(std::clamp(n, 1, kMaxThreads));
  std::lock_guard<std::mutex> lock(g_pool_mu);
  g_pool = std::move(pool);
}

void ParallelFor(int64_t n, int64_t grain,
                 const std::function<void(int64_t, int64_t, int64_t)>& fn) {
  grain = std::max<int64_t>(1, grain);
  const int64_t chunks = NumChunks(n, grain);
  auto run_chunk = [&](int64_t c) { fn(c, c * grain, std::min(n, (c + 1) * grain)); };
  if (chunks == 0) return;
  if (chunks > 1 && !tls_in_pool) {
    auto pool = Pool();
    if (pool->num_threads() > 1 && pool->TryRun(chunks, run_chunk)) return;
  }
  for (int64_t c = 0; c < chunks; ++c) run_chunk(c);
}

}  // namespace hiroc
