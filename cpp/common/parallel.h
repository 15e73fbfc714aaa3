// A small persistent thread pool for the batched kernels (tokenizer, GRPO loss, later the env pool).
// Work is split into fixed chunks that depend only on (n, grain), so per-chunk partial sums reduce
// in the same order whatever the thread count: results are bit-identical run to run.
#pragma once

#include <cstdint>
#include <functional>

namespace hiroc {

// Threads used by ParallelFor, the caller included. Defaults to HIROC_NUM_THREADS or the core count.
int GetNumThreads();
// Clamped to [1, 1024]; rebuilds the shared pool. Safe to call between kernel calls.
void SetNumThreads(int n);

inline int64_t NumChunks(int64_t n, int64_t grain) { return n <= 0 ? 0 : (n + grain - 1) / grain; }

// Calls fn(chunk, begin, end) for every chunk of [0, n). Runs inline when the pool is busy (another
// caller holds it) or when called from inside a pool worker, so it never deadlocks.
void ParallelFor(int64_t n, int64_t grain,
                 const std::function<void(int64_t chunk, int64_t begin, int64_t end)>& fn);

}  // namespace hiroc
