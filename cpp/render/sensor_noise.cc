// ImageNet-C's blurs and fog on a uint8 RGB frame, through cv::Mat headers over the caller's buffer
// (OpenCV core and imgproc only). The severity tables are for a 128-pixel side: near the geometric
// mean of ImageNet-C's 224-pixel and Tiny-ImageNet-C's 64-pixel values (make_imagenet_c.py and
// make_tinyimagenet_c.py), nudged so each level corrupts more than the last. Fog opacity is ours.
#include "cpp/render/sensor_noise.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <utility>
#include <vector>

namespace hiroc::render {
namespace {

constexpr double kRefSide = 128.0;
constexpr double kTwoPi = 6.283185307179586;

// severity tables, indexed by level - 1
constexpr double kGaussianSigma[5] = {0.75, 1.3, 1.85, 2.4, 3.25};
constexpr double kMotionSigma[5] = {1.8, 2.9, 4.3, 6.0, 7.3};
constexpr double kZoomMax[5] = {1.08, 1.13, 1.18, 1.22, 1.28};
struct FogParams {
  double opacity;  // weight of the fog layer
  double decay;    // plasma roughness: ImageNet-C's wibbledecay, smaller is patchier
};
constexpr FogParams kFog[5] = {{0.22, 2.4}, {0.35, 2.4}, {0.48, 2.0}, {0.6, 1.7}, {0.7, 1.55}};
struct GlassParams {
  double sigma;
  int delta;  // largest swap offset per axis, pixels
  int iterations;
};
constexpr GlassParams kGlass[5] = {
    {0.5, 1, 1}, {0.6, 1, 2}, {0.75, 2, 1}, {0.9, 2, 2}, {1.1, 3, 2}};

// SplitMix64 (Steele, Lea & Flood 2014): a counter hashed by a fixed mixer, ~1 ns a draw against
// ~6 ns for std::mt19937_64, and a glass-blur frame draws one number per pixel and pass. Floats
// come from the top 53 bits, bounded integers from a multiply-shift, so the bytes depend on no
// standard library's distributions.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  }
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }  // [0, 1)

 private:
  uint64_t state_;
};

// an integer in [0, span) from 32 random bits (Lemire's multiply-shift; bias < span / 2^32)
int Bounded(uint64_t bits32, uint64_t span) { return static_cast<int>((bits32 * span) >> 32); }

// skimage.filters.gaussian as ImageNet-C calls it (edges replicated, "nearest"), truncated at
// 3 sigma. sepFilter2D with a float kernel: OpenCV 4.6's bit-exact 8-bit GaussianBlur is ~3x
// slower at these sizes.
void Blur(cv::Mat& img, double sigma) {
  const int ksize = 2 * static_cast<int>(std::ceil(3.0 * sigma)) + 1;
  const cv::Mat kernel = cv::getGaussianKernel(ksize, sigma, CV_32F);
  cv::Mat out;
  cv::sepFilter2D(img, out, CV_8U, kernel, kernel, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
  out.copyTo(img);
}

// ImageNet-C's Wand motion blur (as re-implemented by imagecorruptions): a one-sided streak, tap i
// weighted exp(-i^2 / 2 sigma^2) and shifted i pixels along the direction, rounded to whole pixels,
// edges replicated. Integer shifts make each tap a contiguous multiply-add over a padded copy.
void MotionBlur(cv::Mat& img, double sigma, double angle) {
  const int taps = static_cast<int>(std::ceil(3.0 * sigma)) + 1;
  const int pad = taps - 1;
  cv::Mat padded8, padded;
  cv::copyMakeBorder(img, padded8, pad, pad, pad, pad, cv::BORDER_REPLICATE);
  padded8.convertTo(padded, CV_32F);

  std::vector<float> weight(taps);
  std::vector<std::pair<int, int>> shift(taps);  // (dy, dx)
  double total = 0.0;
  for (int i = 0; i < taps; ++i) total += std::exp(-0.5 * i * i / (sigma * sigma));
  for (int i = 0; i < taps; ++i) {
    weight[i] = static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)) / total);
    shift[i] = {static_cast<int>(std::lround(i * std::sin(angle))),
                static_cast<int>(std::lround(i * std::cos(angle)))};
  }

  const int rows = img.rows, row_len = img.cols * 3;
  cv::Mat acc(img.size(), CV_32FC3, cv::Scalar::all(0));
  for (int i = 0; i < taps; ++i) {
    const float w = weight[i];
    const auto [dy, dx] = shift[i];
    for (int y = 0; y < rows; ++y) {
      const float* src = padded.ptr<float>(y + pad + dy) + 3 * (pad + dx);
      float* dst = acc.ptr<float>(y);
      for (int k = 0; k < row_len; ++k) dst[k] += w * src[k];
    }
  }
  acc.convertTo(img, CV_8U);
}

// ImageNet-C's zoom blur: the mean of the frame magnified about its centre by factors from 1 to
// zmax. Here n = 2^k factors r^0 .. r^(n-1) (r = zmax^(1/(n-1))), summed by doubling, since
// magnifications about one centre compose: A <- (A + Zoom(A, r^(2^j))) / 2 for j < k, k warps for
// n copies. n is set so neighbouring copies sit at most ~1.5 px apart at the edge midpoints, which
// keeps the streaks smooth at any size (ImageNet-C's fixed 0.01-0.03 steps are 1-3 px at 224).
void ZoomBlur(cv::Mat& img, double zmax) {
  const double reach = (zmax - 1.0) * 0.5 * std::max(img.rows, img.cols);
  int k = 3;
  while ((1 << k) - 1 < reach / 1.5 && k < 8) ++k;
  const double r = std::pow(zmax, 1.0 / ((1 << k) - 1));
  const double cx = 0.5 * (img.cols - 1), cy = 0.5 * (img.rows - 1);
  cv::Mat acc, zoomed;
  img.convertTo(acc, CV_32F);
  double z = r;
  for (int j = 0; j < k; ++j, z *= z) {
    const cv::Matx23d m(z, 0.0, (1.0 - z) * cx, 0.0, z, (1.0 - z) * cy);
    cv::warpAffine(acc, zoomed, m, img.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    cv::accumulateWeighted(zoomed, acc, 0.5);
  }
  acc.convertTo(img, CV_8U);
}

// ImageNet-C's plasma fractal: diamond-square on a torus of side 2^k, the noise amplitude divided
// by decay^2 per octave (their wibble * uniform(-wibble, wibble)), then scaled to [0, 1].
std::vector<float> Plasma(int side, double decay, Rng& rng) {
  const int mask = side - 1;
  std::vector<double> m(static_cast<size_t>(side) * side, 0.0);
  auto at = [&](int y, int x) -> double& {
    return m[static_cast<size_t>(y & mask) * side + (x & mask)];
  };
  double amp = 1.0;
  for (int step = side; step >= 2; step /= 2, amp /= decay * decay) {
    const int h = step / 2;
    // squares: each centre from its four corners
    for (int y = 0; y < side; y += step) {
      for (int x = 0; x < side; x += step) {
        const double sum = at(y, x) + at(y + step, x) + at(y, x + step) + at(y + step, x + step);
        at(y + h, x + h) = sum / 4 + amp * (2.0 * rng.Uniform() - 1.0);
      }
    }
    // diamonds: each edge midpoint from the two corners and the two centres beside it
    for (int y = 0; y < side; y += step) {
      for (int x = 0; x < side; x += step) {
        const double top = at(y, x) + at(y, x + step) + at(y - h, x + h) + at(y + h, x + h);
        at(y, x + h) = top / 4 + amp * (2.0 * rng.Uniform() - 1.0);
        const double left = at(y, x) + at(y + step, x) + at(y + h, x - h) + at(y + h, x + h);
        at(y + h, x) = left / 4 + amp * (2.0 * rng.Uniform() - 1.0);
      }
    }
  }
  const auto [lo, hi] = std::minmax_element(m.begin(), m.end());
  const double offset = *lo, range = std::max(*hi - *lo, 1e-12);
  std::vector<float> out(m.size());
  for (size_t i = 0; i < m.size(); ++i) out[i] = static_cast<float>((m[i] - offset) / range);
  return out;
}

// ImageNet-C adds the plasma and rescales, which is a blend toward the plasma's own grey levels
// (including black). Real fog only lifts toward grey-white, so the layer here spans 50%..100%
// white: contrast drops by (1 - opacity) and dark regions brighten.
void Fog(cv::Mat& img, const FogParams& p, Rng& rng) {
  int side = 1;
  while (side < std::max(img.rows, img.cols)) side *= 2;
  const std::vector<float> plasma = Plasma(side, p.decay, rng);
  const float a = static_cast<float>(p.opacity);
  const float keep = 1.0f - a;
  for (int y = 0; y < img.rows; ++y) {
    uint8_t* row = img.ptr<uint8_t>(y);
    const float* fog = plasma.data() + static_cast<size_t>(y) * side;
    for (int x = 0; x < img.cols; ++x) {
      const float layer = a * 255.0f * (0.5f + 0.5f * fog[x]);
      for (int c = 0; c < 3; ++c) {
        const float v = keep * row[3 * x + c] + layer;
        row[3 * x + c] = static_cast<uint8_t>(std::min(255.0f, v + 0.5f));
      }
    }
  }
}

// ImageNet-C's glass blur: blur, shuffle locally, blur. The shuffle walks the interior from the
// bottom-right swapping each pixel with one at most delta away per axis (so pixels can drift
// further over later swaps); ImageNet-C's randint(-d, d) excludes +d, here the offsets are
// symmetric.
void GlassBlur(cv::Mat& img, const GlassParams& p, double scale, Rng& rng) {
  const double sigma = p.sigma * scale;
  const int delta = std::max(1, static_cast<int>(std::lround(p.delta * scale)));
  const uint64_t span = 2 * delta + 1;
  Blur(img, sigma);
  for (int it = 0; it < p.iterations; ++it) {
    for (int y = img.rows - 1 - delta; y >= delta; --y) {
      for (int x = img.cols - 1 - delta; x >= delta; --x) {
        const uint64_t r = rng.Next();
        const int dy = Bounded(r & 0xffffffffu, span) - delta;
        const int dx = Bounded(r >> 32, span) - delta;
        uint8_t* a = img.ptr<uint8_t>(y) + 3 * x;
        uint8_t* b = img.ptr<uint8_t>(y + dy) + 3 * (x + dx);
        std::swap(a[0], b[0]);
        std::swap(a[1], b[1]);
        std::swap(a[2], b[2]);
      }
    }
  }
  Blur(img, sigma);
}

}  // namespace

SensorNoise ParseSensorNoise(const std::string& name) {
  for (SensorNoise kind : kSensorNoises) {
    if (SensorNoiseName(kind) == name) return kind;
  }
  std::string valid;
  for (SensorNoise kind : kSensorNoises) {
    valid += (valid.empty() ? "" : ", ") + SensorNoiseName(kind);
  }
  throw std::invalid_argument("unknown sensor noise '" + name + "'; expected one of: " + valid);
}

std::string SensorNoiseName(SensorNoise kind) {
  switch (kind) {
    case SensorNoise::kMotionBlur:
      return "motion_blur";
    case SensorNoise::kGaussianBlur:
      return "gaussian_blur";
    case SensorNoise::kZoomBlur:
      return "zoom_blur";
    case SensorNoise::kFog:
      return "fog";
    case SensorNoise::kGlassBlur:
      return "glass_blur";
  }
  throw std::invalid_argument("invalid SensorNoise value " +
                              std::to_string(static_cast<int>(kind)));
}

void ApplySensorNoise(SensorNoise kind, int level, uint64_t seed, uint8_t* rgb, int height,
                      int width) {
  if (level < 1 || level > kMaxSensorNoiseLevel) {
    throw std::invalid_argument("sensor noise level must be 1..5, got " + std::to_string(level));
  }
  if (rgb == nullptr) throw std::invalid_argument("sensor noise: null image buffer");
  if (height < kMinSensorNoiseSide || width < kMinSensorNoiseSide) {
    throw std::invalid_argument("sensor noise needs an image of at least 8x8, got " +
                                std::to_string(height) + "x" + std::to_string(width));
  }
  cv::Mat img(height, width, CV_8UC3, rgb);
  const double scale = std::min(height, width) / kRefSide;
  const int i = level - 1;
  Rng rng(seed);
  switch (kind) {
    case SensorNoise::kMotionBlur:
      MotionBlur(img, kMotionSigma[i] * scale, kTwoPi * rng.Uniform());
      return;
    case SensorNoise::kGaussianBlur:
      Blur(img, kGaussianSigma[i] * scale);
      return;
    case SensorNoise::kZoomBlur:
      ZoomBlur(img, kZoomMax[i]);
      return;
    case SensorNoise::kFog:
      Fog(img, kFog[i], rng);
      return;
    case SensorNoise::kGlassBlur:
      GlassBlur(img, kGlass[i], scale, rng);
      return;
  }
  throw std::invalid_argument("invalid SensorNoise value " +
                              std::to_string(static_cast<int>(kind)));
}

}  // namespace hiroc::render
