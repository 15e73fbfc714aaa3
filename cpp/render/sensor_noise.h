// LIBERO-Plus "sensor noise" perturbations of the agentview image: motion, Gaussian, zoom and glass
// blur and fog, each at severity 1..5. The recipes are ImageNet-C's (Hendrycks & Dietterich 2019,
// make_imagenet_c.py), with parameters set for 128x128 frames and scaled by min(H, W) / 128.
#pragma once

#include <array>
#include <cstdint>
#include <string>

namespace hiroc::render {

enum class SensorNoise { kMotionBlur, kGaussianBlur, kZoomBlur, kFog, kGlassBlur };

inline constexpr std::array<SensorNoise, 5> kSensorNoises = {
    SensorNoise::kMotionBlur, SensorNoise::kGaussianBlur, SensorNoise::kZoomBlur, SensorNoise::kFog,
    SensorNoise::kGlassBlur};
inline constexpr int kMaxSensorNoiseLevel = 5;  // levels are 1..5
inline constexpr int kMinSensorNoiseSide = 8;   // smallest height or width accepted

// "motion_blur" | "gaussian_blur" | "zoom_blur" | "fog" | "glass_blur"; std::invalid_argument
// naming the valid names otherwise.
SensorNoise ParseSensorNoise(const std::string& name);
std::string SensorNoiseName(SensorNoise kind);

// Corrupts `rgb`, (height, width, 3) uint8 row-major, in place. The same (kind, level, seed, image)
// gives the same bytes; the seed draws the motion direction, the fog pattern and the glass-blur
// shuffles (Gaussian and zoom blur ignore it). No shared state: safe to call from many threads.
// std::invalid_argument for a level outside 1..5, a null buffer or a side under
// kMinSensorNoiseSide.
void ApplySensorNoise(SensorNoise kind, int level, uint64_t seed, uint8_t* rgb, int height,
                      int width);

}  // namespace hiroc::render
