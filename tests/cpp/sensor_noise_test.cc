// Sensor-noise perturbations on a textured frame: each kind corrupts more at each level, is
// deterministic in its seed, keeps brightness (blurs) or lifts it toward grey-white (fog), and
// works on non-square and small frames without touching bytes outside the image.
#include "cpp/render/sensor_noise.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace hiroc::render {
namespace {

using Image = std::vector<uint8_t>;

// Sinusoids, 8- and 32-pixel checkers and a little noise, per channel, in 20..235 so nothing
// saturates; the coarse checker keeps the strongest blurs finding structure to smear.
Image Textured(int h, int w, uint32_t seed = 7) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> noise(-12, 12);
  Image img(static_cast<size_t>(h) * w * 3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      for (int c = 0; c < 3; ++c) {
        const double wave = 40.0 * std::sin(x / (3.0 + c)) * std::cos(y / (5.0 - c));
        const double fine = (x / 8 + y / 8) % 2 ? 25.0 : -25.0;
        const double coarse = (x / 32 + y / 32) % 2 ? 30.0 : -30.0;
        const double v = 128.0 + wave + fine + coarse + noise(rng);
        img[(static_cast<size_t>(y) * w + x) * 3 + c] =
            static_cast<uint8_t>(std::min(235.0, std::max(20.0, v)));
      }
    }
  }
  return img;
}

Image Apply(SensorNoise kind, int level, uint64_t seed, Image img, int h, int w) {
  ApplySensorNoise(kind, level, seed, img.data(), h, w);
  return img;
}

double MeanAbsDiff(const Image& a, const Image& b) {
  double sum = 0.0;
  for (size_t i = 0; i < a.size(); ++i) sum += std::abs(int(a[i]) - int(b[i]));
  return sum / static_cast<double>(a.size());
}

double Mean(const Image& a) {
  double sum = 0.0;
  for (uint8_t v : a) sum += v;
  return sum / static_cast<double>(a.size());
}

double Std(const Image& a) {
  const double m = Mean(a);
  double ss = 0.0;
  for (uint8_t v : a) ss += (v - m) * (v - m);
  return std::sqrt(ss / static_cast<double>(a.size()));
}

bool Seeded(SensorNoise kind) {
  return kind == SensorNoise::kMotionBlur || kind == SensorNoise::kFog ||
         kind == SensorNoise::kGlassBlur;
}

TEST(SensorNoise, NamesRoundTrip) {
  for (SensorNoise kind : kSensorNoises) EXPECT_EQ(ParseSensorNoise(SensorNoiseName(kind)), kind);
  EXPECT_EQ(ParseSensorNoise("glass_blur"), SensorNoise::kGlassBlur);
}

TEST(SensorNoise, UnknownNameThrowsListingTheValidOnes) {
  try {
    ParseSensorNoise("snow");
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("snow"), std::string::npos) << msg;
    for (SensorNoise kind : kSensorNoises) {
      EXPECT_NE(msg.find(SensorNoiseName(kind)), std::string::npos) << msg;
    }
  }
  EXPECT_THROW(ParseSensorNoise("Fog"), std::invalid_argument);
  EXPECT_THROW(ParseSensorNoise(""), std::invalid_argument);
}

TEST(SensorNoise, BadLevelSizeOrBufferThrows) {
  Image img = Textured(16, 16);
  const Image before = img;
  for (SensorNoise kind : kSensorNoises) {
    for (int level : {-1, 0, 6}) {
      EXPECT_THROW(ApplySensorNoise(kind, level, 0, img.data(), 16, 16), std::invalid_argument);
    }
    EXPECT_THROW(ApplySensorNoise(kind, 3, 0, img.data(), 7, 16), std::invalid_argument);
    EXPECT_THROW(ApplySensorNoise(kind, 3, 0, img.data(), 16, 7), std::invalid_argument);
    EXPECT_THROW(ApplySensorNoise(kind, 3, 0, nullptr, 16, 16), std::invalid_argument);
  }
  EXPECT_EQ(img, before);  // rejected calls leave the image alone
}

TEST(SensorNoise, CorruptsMoreAtEachLevel) {
  const Image img = Textured(128, 128);
  for (SensorNoise kind : kSensorNoises) {
    for (uint64_t seed : {11ull, 12ull, 13ull}) {
      SCOPED_TRACE(SensorNoiseName(kind) + " seed " + std::to_string(seed));
      std::vector<double> d;
      for (int level = 1; level <= kMaxSensorNoiseLevel; ++level) {
        d.push_back(MeanAbsDiff(Apply(kind, level, seed, img, 128, 128), img));
      }
      EXPECT_GT(d[0], 2.0);
      EXPECT_GT(d[2], 6.0);
      for (int i = 1; i < kMaxSensorNoiseLevel; ++i) {
        EXPECT_GT(d[i], d[i - 1] + 0.5) << "level " << i + 1;  // strictly, with a margin
      }
    }
  }
}

TEST(SensorNoise, SameSeedSameBytes) {
  const Image img = Textured(128, 128);
  for (SensorNoise kind : kSensorNoises) {
    for (int level : {1, 3, 5}) {
      for (uint64_t seed : {0ull, 42ull, 0xdeadbeefcafef00dull}) {
        EXPECT_EQ(Apply(kind, level, seed, img, 128, 128), Apply(kind, level, seed, img, 128, 128))
            << SensorNoiseName(kind) << " level " << level << " seed " << seed;
      }
    }
  }
}

TEST(SensorNoise, DifferentSeedDifferentBytes) {
  const Image img = Textured(128, 128);
  for (SensorNoise kind : kSensorNoises) {
    if (!Seeded(kind)) continue;
    for (int level : {1, 3, 5}) {
      EXPECT_NE(Apply(kind, level, 1, img, 128, 128), Apply(kind, level, 2, img, 128, 128))
          << SensorNoiseName(kind) << " level " << level;
    }
  }
  // the unseeded blurs really ignore the seed
  EXPECT_EQ(Apply(SensorNoise::kGaussianBlur, 3, 1, img, 128, 128),
            Apply(SensorNoise::kGaussianBlur, 3, 2, img, 128, 128));
  EXPECT_EQ(Apply(SensorNoise::kZoomBlur, 3, 1, img, 128, 128),
            Apply(SensorNoise::kZoomBlur, 3, 2, img, 128, 128));
}

TEST(SensorNoise, BlursKeepBrightness) {
  const Image img = Textured(128, 128);
  for (SensorNoise kind : kSensorNoises) {
    if (kind == SensorNoise::kFog) continue;
    for (int level = 1; level <= kMaxSensorNoiseLevel; ++level) {
      for (uint64_t seed : {3ull, 4ull}) {
        EXPECT_NEAR(Mean(Apply(kind, level, seed, img, 128, 128)), Mean(img), 2.5)
            << SensorNoiseName(kind) << " level " << level;
      }
    }
  }
}

TEST(SensorNoise, UniformFrameIsAFixedPointOfTheBlurs) {
  const Image flat(64 * 48 * 3, 137);
  for (SensorNoise kind : kSensorNoises) {
    if (kind == SensorNoise::kFog) continue;
    EXPECT_EQ(Apply(kind, 5, 9, flat, 64, 48), flat) << SensorNoiseName(kind);
  }
}

// Least-squares slope of out against in over all bytes: 1 - opacity for a blend toward a layer
// that does not depend on the frame.
double Slope(const Image& in, const Image& out) {
  const double mi = Mean(in), mo = Mean(out);
  double cov = 0.0, var = 0.0;
  for (size_t i = 0; i < in.size(); ++i) {
    cov += (in[i] - mi) * (out[i] - mo);
    var += (in[i] - mi) * (in[i] - mi);
  }
  return cov / var;
}

TEST(SensorNoise, FogBrightensAndFlattens) {
  const Image img = Textured(128, 128);
  Image dim = img;  // 10..118: nothing clips, so the slope is the blend's alone
  for (uint8_t& v : dim) v /= 2;
  double prev_std = Std(img), prev_slope = 1.0;
  for (int level = 1; level <= kMaxSensorNoiseLevel; ++level) {
    const Image out = Apply(SensorNoise::kFog, level, 5, img, 128, 128);
    EXPECT_GT(Mean(out), Mean(img) + 10.0) << "level " << level;
    EXPECT_LT(Std(out), prev_std) << "level " << level;
    prev_std = Std(out);
    const double slope = Slope(dim, Apply(SensorNoise::kFog, level, 5, dim, 128, 128));
    EXPECT_LT(slope, prev_slope - 0.05) << "level " << level;
    prev_slope = slope;
  }
  EXPECT_LT(prev_slope, 0.5);
  // a dark frame is lifted, never darkened
  const Image dark(32 * 32 * 3, 10);
  const Image fogged = Apply(SensorNoise::kFog, 1, 5, dark, 32, 32);
  for (uint8_t v : fogged) ASSERT_GT(v, 10);
}

TEST(SensorNoise, GreyStaysGrey) {
  Image grey = Textured(96, 128);
  for (size_t i = 0; i < grey.size(); i += 3) grey[i + 1] = grey[i + 2] = grey[i];
  for (SensorNoise kind : kSensorNoises) {
    for (int level : {1, 3, 5}) {
      const Image out = Apply(kind, level, 8, grey, 96, 128);
      for (size_t i = 0; i < out.size(); i += 3) {
        ASSERT_TRUE(out[i] == out[i + 1] && out[i] == out[i + 2])
            << SensorNoiseName(kind) << " level " << level << " pixel " << i / 3;
      }
    }
  }
}

// Half-turned frames: the unseeded blurs are symmetric about the centre, up to OpenCV's 1/32-pixel
// interpolation grid.
TEST(SensorNoise, UnseededBlursCommuteWithAHalfTurn) {
  const int h = 96, w = 128;
  auto half_turn = [&](const Image& a) {
    Image b(a.size());
    for (int p = 0; p < h * w; ++p) {
      for (int c = 0; c < 3; ++c) b[(h * w - 1 - p) * 3 + c] = a[p * 3 + c];
    }
    return b;
  };
  const Image img = Textured(h, w);
  for (SensorNoise kind : {SensorNoise::kGaussianBlur, SensorNoise::kZoomBlur}) {
    for (int level : {1, 5}) {
      const Image a = half_turn(Apply(kind, level, 0, img, h, w));
      const Image b = Apply(kind, level, 0, half_turn(img), h, w);
      EXPECT_LT(MeanAbsDiff(a, b), 0.25) << SensorNoiseName(kind) << " level " << level;
    }
  }
}

// Intensity-weighted second moments of a frame: the ratio of the small to the large eigenvalue
// (1 for an isotropic spot, near 0 for a line).
double Anisotropy(const Image& img, int h, int w) {
  double s = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const double v = img[(static_cast<size_t>(y) * w + x) * 3];
      s += v, sx += v * x, sy += v * y, sxx += v * x * x, syy += v * y * y, sxy += v * x * y;
    }
  }
  const double mx = sx / s, my = sy / s;
  const double a = sxx / s - mx * mx, b = sxy / s - mx * my, c = syy / s - my * my;
  const double root = std::sqrt((a - c) * (a - c) / 4 + b * b);
  return ((a + c) / 2 - root) / ((a + c) / 2 + root);
}

TEST(SensorNoise, MotionBlurSmearsAlongOneLine) {
  const int n = 65;
  Image dot(n * n * 3, 0);
  for (int y = 31; y <= 33; ++y) {
    for (int x = 31; x <= 33; ++x) {
      for (int c = 0; c < 3; ++c) dot[(y * n + x) * 3 + c] = 255;
    }
  }
  std::vector<Image> streaks;
  for (uint64_t seed = 0; seed < 6; ++seed) {
    streaks.push_back(Apply(SensorNoise::kMotionBlur, 5, seed, dot, n, n));
    EXPECT_LT(Anisotropy(streaks.back(), n, n), 0.25) << "seed " << seed;
  }
  EXPECT_GT(Anisotropy(Apply(SensorNoise::kGaussianBlur, 5, 0, dot, n, n), n, n), 0.9);
  int distinct = 0;  // the seed picks the direction
  for (size_t i = 1; i < streaks.size(); ++i) distinct += streaks[i] != streaks[0];
  EXPECT_EQ(distinct, 5);
}

TEST(SensorNoise, NonSquareAndSmallFramesStayInBounds) {
  const size_t guard = 256;
  for (auto [h, w] : {std::pair{96, 160}, std::pair{160, 96}, std::pair{8, 8}, std::pair{8, 13},
                      std::pair{13, 8}}) {
    const Image img = Textured(h, w);
    for (SensorNoise kind : kSensorNoises) {
      for (int level = 1; level <= kMaxSensorNoiseLevel; ++level) {
        Image buf(guard + img.size() + guard, 0x5A);
        std::fill(buf.begin(), buf.begin() + guard, 0xA5);
        std::copy(img.begin(), img.end(), buf.begin() + guard);
        ApplySensorNoise(kind, level, 13, buf.data() + guard, h, w);
        for (size_t i = 0; i < guard; ++i) {
          ASSERT_EQ(buf[i], 0xA5);
          ASSERT_EQ(buf[buf.size() - 1 - i], 0x5A);
        }
        if (h >= 96 && level == 3) {
          const Image out(buf.begin() + guard, buf.end() - guard);
          EXPECT_GT(MeanAbsDiff(out, img), 4.0) << SensorNoiseName(kind) << " " << h << "x" << w;
        }
      }
    }
  }
}

// The same scene at twice the resolution is corrupted about as much: lengths scale with the side.
TEST(SensorNoise, StrengthScalesWithImageSize) {
  const Image small = Textured(64, 64);
  Image big(128 * 128 * 3);
  for (int y = 0; y < 128; ++y) {
    for (int x = 0; x < 128; ++x) {
      for (int c = 0; c < 3; ++c) {
        big[(y * 128 + x) * 3 + c] = small[((y / 2) * 64 + x / 2) * 3 + c];
      }
    }
  }
  auto shrink = [](const Image& b) {
    Image s(64 * 64 * 3);
    for (int y = 0; y < 64; ++y) {
      for (int x = 0; x < 64; ++x) {
        for (int c = 0; c < 3; ++c) {
          const int sum =
              b[((2 * y) * 128 + 2 * x) * 3 + c] + b[((2 * y) * 128 + 2 * x + 1) * 3 + c] +
              b[((2 * y + 1) * 128 + 2 * x) * 3 + c] + b[((2 * y + 1) * 128 + 2 * x + 1) * 3 + c];
          s[(y * 64 + x) * 3 + c] = static_cast<uint8_t>((sum + 2) / 4);
        }
      }
    }
    return s;
  };
  for (SensorNoise kind :
       {SensorNoise::kGaussianBlur, SensorNoise::kMotionBlur, SensorNoise::kZoomBlur}) {
    for (int level : {2, 4}) {
      const double d_small = MeanAbsDiff(Apply(kind, level, 21, small, 64, 64), small);
      const double d_big = MeanAbsDiff(shrink(Apply(kind, level, 21, big, 128, 128)), small);
      EXPECT_NEAR(d_big / d_small, 1.0, 0.3) << SensorNoiseName(kind) << " level " << level;
    }
  }
}

}  // namespace
}  // namespace hiroc::render
