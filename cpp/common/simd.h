// Helpers for the row kernels: per-ISA clones (the loader picks AVX-512, AVX2 or baseline code at
// run time, so one build runs anywhere) and an exp that the compiler can vectorize.
#pragma once

#include <cstdint>

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define HIROC_MULTIVERSION __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define HIROC_MULTIVERSION
#endif

namespace hiroc {

// exp(x) for x <= 0 (softmax after max subtraction), relative error ~2e-7 over [-87, 0]; 0 below
// -87 (and for -inf). Branch-free so loops over it vectorize.
__attribute__((always_inline)) inline float ExpNonPositive(float x) {
  constexpr float kLog2e = 1.44269504088896341f;
  constexpr float kLn2Hi = 0.693359375f;
  constexpr float kLn2Lo = -2.12194440e-4f;
  constexpr float kRound = 12582912.0f;  // 1.5 * 2^23: adding it rounds to an integer
  const bool underflow = !(x > -87.0f);
  x = underflow ? -87.0f : x;
  const float n = (x * kLog2e + kRound) - kRound;
  const float r = (x - n * kLn2Hi) - n * kLn2Lo;  // Cody-Waite reduction, |r| <= ln2/2
  // Cephes expf polynomial for e^r on [-ln2/2, ln2/2].
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * r * r + r + 1.0f;
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  return underflow ? 0.0f : p * __builtin_bit_cast(float, bits);
}

}  // namespace hiroc
