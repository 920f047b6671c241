// splitmix64 streams: the core's random draws (uniform restarts, symmetry maps), deterministic and independent
// of the thread count, each stream seeded per target or per row.
#pragma once
#include <cstdint>

namespace morphik {

// Advances the stream s and returns its next 64 random bits.
inline std::uint64_t splitmix(std::uint64_t& s) {
  std::uint64_t z = (s += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// A double uniform in [0, 1) from the stream s (53 random bits).
inline double uniform01(std::uint64_t& s) { return (double)(splitmix(s) >> 11) * 0x1.0p-53; }

}  // namespace morphik
