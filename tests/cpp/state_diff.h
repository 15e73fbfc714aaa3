// Test helper: a readable account of where two flat state vectors differ.
#pragma once

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace hiroc::testing_util {

// "" when a and b are bit-identical; otherwise how many entries differ, the largest absolute
// difference and the first few differing indices with both values at full precision.
inline std::string StateDiff(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) {
    return "sizes differ: " + std::to_string(a.size()) + " vs " + std::to_string(b.size());
  }
  int count = 0;
  double worst = 0;
  std::string first;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i]))) continue;
    ++count;
    worst = std::max(worst, std::abs(a[i] - b[i]));
    if (count <= 6) {
      char buf[96];
      std::snprintf(buf, sizeof(buf), " [%zu] %.17g vs %.17g;", i, a[i], b[i]);
      first += buf;
    }
  }
  if (count == 0) return "";
  char head[96];
  std::snprintf(head, sizeof(head), "%d of %zu entries differ (max |diff| %.3g):", count, a.size(),
                worst);
  return head + first;
}

}  // namespace hiroc::testing_util
