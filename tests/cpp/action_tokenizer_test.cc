// Tokenizer against OpenVLA's formula written out here: edges, digitize, round trip, bad input.
#include "cpp/tokenize/action_tokenizer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

namespace hiroc::tokenize {
namespace {

ActionStats UnitStats(int dim) {
  ActionStats s;
  s.q01.assign(dim, -1.f);
  s.q99.assign(dim, 1.f);
  s.mean.assign(dim, 0.f);
  s.std.assign(dim, 1.f);
  s.min.assign(dim, -1.f);
  s.max.assign(dim, 1.f);
  s.mask.assign(dim, 1);
  s.mask[dim - 1] = 0;
  return s;
}

// np.digitize(x, edges) for increasing edges: the number of edges <= x.
int Digitize(double x, const std::array<double, kNumBins>& edges) {
  return static_cast<int>(std::upper_bound(edges.begin(), edges.end(), x) - edges.begin());
}

TEST(ActionTokenizer, EdgesAndCentersAreLinspace) {
  ActionTokenizer tok(UnitStats(7), 256);
  EXPECT_EQ(tok.edges().front(), -1.0);
  EXPECT_EQ(tok.edges().back(), 1.0);
  for (int i = 1; i < kNumBins; ++i) EXPECT_NEAR(tok.edges()[i] - tok.edges()[i - 1], 2.0 / 255, 1e-15);
  EXPECT_NEAR(tok.centers()[0], -1.0 + 1.0 / 255, 1e-15);
}

TEST(ActionTokenizer, MatchesDigitizeFormula) {
  ActionTokenizer tok(UnitStats(7), 32000);
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1.2f, 1.2f);
  const int rows = 5000;
  std::vector<float> a(rows * 7);
  for (auto& x : a) x = u(rng);
  // exact edges and the ends
  for (int i = 0; i < kNumBins; ++i) a[i] = static_cast<float>(tok.edges()[i]);
  std::vector<int64_t> t(a.size());
  ASSERT_EQ(tok.Encode(a.data(), rows, t.data()), -1);
  for (size_t i = 0; i < a.size(); ++i) {
    const int d = i % 7;
    float xn = a[i];
    if (d < 6) xn = 2.f * (a[i] - -1.f) / (1.f - -1.f + 1e-8f) - 1.f;
    xn = std::min(1.f, std::max(-1.f, xn));
    ASSERT_EQ(t[i], 32000 - Digitize(xn, tok.edges())) << "index " << i;
    ASSERT_GE(t[i], tok.vocab_start());
    ASSERT_LT(t[i], tok.vocab_end());
  }
}

TEST(ActionTokenizer, RoundTripWithinOneBin) {
  ActionStats s = UnitStats(7);
  s.q01 = {-0.9f, -0.5f, -0.2f, -0.1f, -0.3f, -0.4f, -1.f};
  s.q99 = {0.8f, 0.6f, 0.3f, 0.15f, 0.2f, 0.5f, 1.f};
  ActionTokenizer tok(s, 256);
  std::mt19937 rng(2);
  const int rows = 2000;
  std::vector<float> a(rows * 7), back(rows * 7);
  for (int i = 0; i < rows * 7; ++i) {
    const int d = i % 7;
    std::uniform_real_distribution<float> u(s.q01[d], s.q99[d]);
    a[i] = u(rng);
  }
  std::vector<int64_t> t(a.size());
  ASSERT_EQ(tok.Encode(a.data(), rows, t.data()), -1);
  ASSERT_EQ(tok.Decode(t.data(), rows, back.data()), -1);
  for (int i = 0; i < rows * 7; ++i) {
    const int d = i % 7;
    const double width = (s.q99[d] - s.q01[d]) / 255.0;  // one bin
    ASSERT_LE(std::abs(back[i] - a[i]), width + 1e-6) << "index " << i;
  }
}

TEST(ActionTokenizer, ConstantDimensionMapsToZero) {
  ActionStats s = UnitStats(2);
  s.q01[0] = s.q99[0] = 0.25f;
  ActionTokenizer tok(s, 256);
  const float a[2] = {3.f, 0.f};
  int64_t t[2];
  ASSERT_EQ(tok.Encode(a, 1, t), -1);
  EXPECT_EQ(t[0], 256 - Digitize(0.0, tok.edges()));
}

TEST(ActionTokenizer, ReportsFirstBadIndex) {
  ActionTokenizer tok(UnitStats(7), 256);
  std::vector<float> a(700, 0.f);
  a[123] = std::nanf("");
  a[400] = INFINITY;
  std::vector<int64_t> t(700);
  EXPECT_EQ(tok.Encode(a.data(), 100, t.data()), 123);
  std::vector<int64_t> tokens(700, 10);
  tokens[77] = 256;
  tokens[90] = -1;
  std::vector<float> out(700);
  EXPECT_EQ(tok.Decode(tokens.data(), 100, out.data()), 77);
}

TEST(ComputeStats, QuantilesMeanStd) {
  const int rows = 1001, dim = 2;
  std::vector<float> a(rows * dim);
  for (int i = 0; i < rows; ++i) {
    a[i * dim] = static_cast<float>(i);          // 0..1000: q01 = 10, q99 = 990
    a[i * dim + 1] = static_cast<float>(rows - i);
  }
  ActionStats s;
  ASSERT_EQ(ComputeStats(a.data(), rows, dim, &s), -1);
  EXPECT_FLOAT_EQ(s.q01[0], 10.f);
  EXPECT_FLOAT_EQ(s.q99[0], 990.f);
  EXPECT_FLOAT_EQ(s.mean[0], 500.f);
  EXPECT_NEAR(s.std[0], std::sqrt((1001.0 * 1001.0 - 1) / 12.0), 1e-3);
  EXPECT_EQ(s.min[1], 1.f);
  EXPECT_EQ(s.max[1], 1001.f);
  a[7] = NAN;
  EXPECT_EQ(ComputeStats(a.data(), rows, dim, &s), 7);
}

}  // namespace
}  // namespace hiroc::tokenize
