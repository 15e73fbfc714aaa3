// Encode/decode loops and the statistics pass. Normalization runs in float32 in the same operation
// order as NumPy on float32 arrays, digitization compares in float64 against the exact edges, so
// tokens match the NumPy formula bit for bit.
#include "cpp/tokenize/action_tokenizer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "cpp/common/parallel.h"

namespace hiroc::tokenize {
namespace {

constexpr int64_t kGrain = 1 << 16;  // elements per parallel chunk

int64_t MinIndex(int64_t a, int64_t b) {
  if (a < 0) return b;
  if (b < 0) return a;
  return std::min(a, b);
}

// Linear-interpolated quantile of sorted-on-demand data, as np.quantile(method="linear").
double Quantile(std::vector<float>& v, double q) {
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<size_t>(std::floor(pos));
  const double t = pos - static_cast<double>(lo);
  std::nth_element(v.begin(), v.begin() + lo, v.end());
  const double a = v[lo];
  if (lo + 1 >= v.size()) return a;
  const double b = *std::min_element(v.begin() + lo + 1, v.end());
  const double d = b - a;
  return t < 0.5 ? a + d * t : b - d * (1.0 - t);
}

}  // namespace

int64_t ComputeStats(const float* actions, int64_t num_rows, int dim, ActionStats* out) {
  out->q01.assign(dim, 0.f);
  out->q99.assign(dim, 0.f);
  out->mean.assign(dim, 0.f);
  out->std.assign(dim, 0.f);
  out->min.assign(dim, 0.f);
  out->max.assign(dim, 0.f);
  if (out->mask.size() != static_cast<size_t>(dim)) out->mask.assign(dim, 1);
  std::vector<int64_t> bad(dim, -1);
  ParallelFor(dim, 1, [&](int64_t, int64_t d0, int64_t d1) {
    std::vector<float> col(num_rows);
    for (int64_t d = d0; d < d1; ++d) {
      double sum = 0.0;
      for (int64_t i = 0; i < num_rows; ++i) {
        const float x = actions[i * dim + d];
        if (!std::isfinite(x)) {
          bad[d] = i * dim + d;
          break;
        }
        col[i] = x;
        sum += x;
      }
      if (bad[d] >= 0) continue;
      const double mean = sum / static_cast<double>(num_rows);
      double ss = 0.0;
      for (float x : col) ss += (x - mean) * (x - mean);
      const auto [mn, mx] = std::minmax_element(col.begin(), col.end());
      out->mean[d] = static_cast<float>(mean);
      out->std[d] = static_cast<float>(std::sqrt(ss / static_cast<double>(num_rows)));
      out->min[d] = *mn;
      out->max[d] = *mx;
      out->q01[d] = static_cast<float>(Quantile(col, 0.01));
      out->q99[d] = static_cast<float>(Quantile(col, 0.99));
    }
  });
  int64_t first = -1;
  for (int64_t b : bad) first = MinIndex(first, b);
  return first;
}

ActionTokenizer::ActionTokenizer(ActionStats stats, int64_t vocab_end)
    : stats_(std::move(stats)), vocab_end_(vocab_end) {
  // np.linspace: start + i * step, with the endpoint set exactly.
  const double step = 2.0 / (kNumBins - 1);
  for (int i = 0; i < kNumBins; ++i) edges_[i] = static_cast<double>(i) * step + -1.0;
  edges_[kNumBins - 1] = 1.0;
  for (int i = 0; i < kNumBins - 1; ++i) centers_[i] = (edges_[i] + edges_[i + 1]) / 2.0;
}

int64_t ActionTokenizer::EncodeRange(const float* in, int64_t begin, int64_t end,
                                     int64_t* out) const {
  const int dim = this->dim();
  const double inv_step = (kNumBins - 1) / 2.0;
  int64_t bad = -1;
  for (int64_t i = begin; i < end; ++i) {
    const int d = static_cast<int>(i % dim);
    const float x = in[i];
    if (!std::isfinite(x)) {
      if (bad < 0) bad = i;
      out[i] = vocab_start();
      continue;
    }
    float xn = x;
    if (stats_.mask[d]) {
      const float lo = stats_.q01[d], hi = stats_.q99[d];
      xn = lo == hi ? 0.f : 2.f * (x - lo) / (hi - lo + 1e-8f) - 1.f;
    }
    xn = std::min(1.f, std::max(-1.f, xn));
    // np.digitize(right=False): the number of edges <= v. Guess arithmetically, fix at the edges.
    const double v = xn;
    int b = static_cast<int>((v + 1.0) * inv_step) + 1;
    b = std::min(kNumBins, std::max(1, b));
    while (b < kNumBins && edges_[b] <= v) ++b;
    while (b > 1 && edges_[b - 1] > v) --b;
    out[i] = vocab_end_ - b;
  }
  return bad;
}

int64_t ActionTokenizer::DecodeRange(const int64_t* in, int64_t begin, int64_t end,
                                     float* out) const {
  const int dim = this->dim();
  int64_t bad = -1;
  for (int64_t i = begin; i < end; ++i) {
    const int d = static_cast<int>(i % dim);
    const int64_t t = in[i];
    if (t < vocab_start() || t >= vocab_end_) {
      if (bad < 0) bad = i;
      out[i] = std::numeric_limits<float>::quiet_NaN();
      continue;
    }
    const int64_t idx = std::min<int64_t>(kNumBins - 2, std::max<int64_t>(0, vocab_end_ - t - 1));
    const double c = centers_[idx];
    if (stats_.mask[d]) {
      const float lo = stats_.q01[d], hi = stats_.q99[d];
      const float range = hi - lo + 1e-8f;
      out[i] = static_cast<float>(0.5 * (c + 1.0) * static_cast<double>(range) +
                                  static_cast<double>(lo));
    } else {
      out[i] = static_cast<float>(c);
    }
  }
  return bad;
}

int64_t ActionTokenizer::Encode(const float* actions, int64_t num_rows, int64_t* tokens) const {
  const int64_t n = num_rows * dim();
  std::vector<int64_t> bad(NumChunks(n, kGrain), -1);
  ParallelFor(n, kGrain, [&](int64_t c, int64_t b, int64_t e) {
    bad[c] = EncodeRange(actions, b, e, tokens);
  });
  int64_t first = -1;
  for (int64_t x : bad) first = MinIndex(first, x);
  return first;
}

int64_t ActionTokenizer::Decode(const int64_t* tokens, int64_t num_rows, float* actions) const {
  const int64_t n = num_rows * dim();
  std::vector<int64_t> bad(NumChunks(n, kGrain), -1);
  ParallelFor(n, kGrain, [&](int64_t c, int64_t b, int64_t e) {
    bad[c] = DecodeRange(tokens, b, e, actions);
  });
  int64_t first = -1;
  for (int64_t x : bad) first = MinIndex(first, x);
  return first;
}

}  // namespace hiroc::tokenize
