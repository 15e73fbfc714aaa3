#include "cpp/render/textures.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace hiroc::render {
namespace {

constexpr int kN = kPatternSize;

uint32_t Hash(uint32_t x, uint32_t y, uint32_t seed) {
  uint32_t h = x * 0x8da6b343u ^ y * 0xd8163841u ^ seed * 0xcb1ab31fu;
  h ^= h >> 13;
  h *= 0x5bd1e995u;
  return h ^ (h >> 15);
}

// Value noise on a `cells`-periodic lattice over the unit square, so it tiles.
double Noise(double u, double v, int cells, uint32_t seed) {
  const double x = u * cells, y = v * cells;
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  const double sx = fx * fx * (3 - 2 * fx), sy = fy * fy * (3 - 2 * fy);
  auto at = [&](int i, int j) {
    const uint32_t a = static_cast<uint32_t>(((i % cells) + cells) % cells);
    const uint32_t b = static_cast<uint32_t>(((j % cells) + cells) % cells);
    return (Hash(a, b, seed) & 0xffff) / 65535.0;
  };
  const double top = at(x0, y0) + sx * (at(x0 + 1, y0) - at(x0, y0));
  const double bottom = at(x0, y0 + 1) + sx * (at(x0 + 1, y0 + 1) - at(x0, y0 + 1));
  return top + sy * (bottom - top);
}

double Fbm(double u, double v, int cells, uint32_t seed) {
  return 0.5 * Noise(u, v, cells, seed) + 0.3 * Noise(u, v, 2 * cells, seed + 1) +
         0.2 * Noise(u, v, 4 * cells, seed + 2);
}

uint8_t Byte(double t) { return static_cast<uint8_t>(std::clamp(t, 0.0, 1.0) * 255.0 + 0.5); }

double Texel(int layer, double u, double v) {
  switch (layer) {
    case kWoodGrain: {
      // long grain along u, bent by low-frequency noise
      const double g = v * 12 + 1.8 * Fbm(u, v, 4, 11);
      const double ring = 0.5 + 0.5 * std::cos(2 * M_PI * g);
      return 0.62 + 0.25 * ring * ring + 0.1 * (Noise(u, v, 64, 12) - 0.5);
    }
    case kClothWeave: {
      const int cu = static_cast<int>(u * 32), cv = static_cast<int>(v * 32);
      const double check = ((cu + cv) & 1) ? 0.85 : 0.65;
      return check + 0.15 * (Noise(u, v, 128, 21) - 0.5);
    }
    case kStoneMottle:
      return 0.45 + 0.55 * Fbm(u, v, 8, 31);
    case kPlainGrain:
      return 0.72 + 0.06 * (Fbm(u, v, 16, 41) - 0.5);
    case kBrushedMetal:
      return 0.55 + 0.4 * Noise(u, v * 0.03125, 128, 51) + 0.05 * Noise(u, v, 32, 52);
    case kPrintedText: {
      // rows of words: dark runs on a light ground
      const int row = static_cast<int>(v * 16);
      const double in_row = v * 16 - row;
      if (in_row < 0.3 || in_row > 0.75) return 0;
      return Noise(u * 4, row / 16.0, 64, 61) > 0.5 ? 1 : 0;
    }
    default:
      return 0.75;
  }
}

}  // namespace

std::vector<uint8_t> MakePatterns() {
  std::vector<uint8_t> out(static_cast<size_t>(kNumPatternLayers) * kN * kN);
  for (int layer = 0; layer < kNumPatternLayers; ++layer) {
    for (int y = 0; y < kN; ++y) {
      for (int x = 0; x < kN; ++x) {
        out[(static_cast<size_t>(layer) * kN + y) * kN + x] =
            Byte(Texel(layer, (x + 0.5) / kN, (y + 0.5) / kN));
      }
    }
  }
  return out;
}

}  // namespace hiroc::render
