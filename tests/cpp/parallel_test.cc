// ParallelFor covers every index once, chunks are fixed by (n, grain), and nesting runs inline.
#include "cpp/common/parallel.h"

#include <gtest/gtest.h>

#include <atomic>
#include <vector>

namespace hiroc {
namespace {

TEST(ParallelFor, CoversEveryIndexOnce) {
  for (int threads : {1, 2, 4}) {
    SetNumThreads(threads);
    std::vector<std::atomic<int>> hits(10007);
    ParallelFor(10007, 64, [&](int64_t, int64_t b, int64_t e) {
      for (int64_t i = b; i < e; ++i) hits[i]++;
    });
    for (auto& h : hits) ASSERT_EQ(h.load(), 1);
  }
}

TEST(ParallelFor, ChunksDependOnlyOnSizeAndGrain) {
  SetNumThreads(3);
  std::vector<int64_t> begin(NumChunks(1000, 7), -1);
  ParallelFor(1000, 7, [&](int64_t c, int64_t b, int64_t) { begin[c] = b; });
  for (size_t c = 0; c < begin.size(); ++c) EXPECT_EQ(begin[c], static_cast<int64_t>(c) * 7);
}

TEST(ParallelFor, NestedCallsRunInline) {
  SetNumThreads(2);
  std::atomic<int64_t> total{0};
  ParallelFor(8, 1, [&](int64_t, int64_t, int64_t) {
    ParallelFor(100, 10, [&](int64_t, int64_t b, int64_t e) { total += e - b; });
  });
  EXPECT_EQ(total.load(), 800);
}

TEST(ParallelFor, PropagatesExceptions) {
  SetNumThreads(2);
  EXPECT_THROW(ParallelFor(100, 1,
                           [](int64_t c, int64_t, int64_t) {
                             if (c == 37) throw std::runtime_error("boom");
                           }),
               std::runtime_error);
  // still usable afterwards
  std::atomic<int> n{0};
  ParallelFor(10, 1, [&](int64_t, int64_t, int64_t) { n++; });
  EXPECT_EQ(n.load(), 10);
}

}  // namespace
}  // namespace hiroc
