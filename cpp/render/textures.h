// The renderer's surface patterns, made once in code (no image assets): tileable grey-level
// layers the shader multiplies into a material's colour, so one set serves every colour.
#pragma once

#include <cstdint>
#include <vector>

namespace hiroc::render {

enum PatternLayer : int {
  kWoodGrain = 0,
  kClothWeave = 1,
  kStoneMottle = 2,
  kPlainGrain = 3,
  kBrushedMetal = 4,
  kPrintedText = 5,
  kNumPatternLayers = 6,
};

constexpr int kPatternSize = 256;  // texels a side, a power of two so the patterns tile

// kNumPatternLayers layers of kPatternSize^2 bytes, layer-major; deterministic.
std::vector<uint8_t> MakePatterns();

}  // namespace hiroc::render
