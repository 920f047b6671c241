#include "morphik/onestep.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <utility>

#include "morphik/parallel.hpp"
#include "scratch.hpp"

#if defined(MORPHIK_ONESTEP_HAS_avx2) || defined(MORPHIK_ONESTEP_HAS_avx512)
#include <cpuid.h>
#endif

namespace morphik {

namespace {

constexpr long kTargetsPerChunk = 16;   // encoder: targets per task
constexpr long kRowsPerChunk = 32;      // head: samples per task (its scratch stays in L2)
constexpr long kMinTargetsPerThread = 64;
constexpr long kMinRowsPerThread = 32;

// `f` as IEEE half bits in `h`, where it is exactly a half (a normal or subnormal one, or zero); false otherwise.
bool exact_half(float f, std::uint16_t& h) {
  std::uint32_t bits;
  std::memcpy(&bits, &f, sizeof bits);
  const std::uint16_t sign = (std::uint16_t)((bits >> 16) & 0x8000u);
  const int e = (int)((bits >> 23) & 0xffu) - 127;
  const std::uint32_t m = bits & 0x7fffffu;
  if ((bits & 0x7fffffffu) == 0) {
    h = sign;
    return true;
  }
  if (e == 128) return false;                // inf, nan
  if (e >= -14 && e <= 15) {                 // normal half: the 13 low mantissa bits must be 0
    if (m & 0x1fffu) return false;
    h = (std::uint16_t)(sign | ((e + 15) << 10) | (m >> 13));
    return true;
  }
  if (e >= -24 && e < -14) {                 // subnormal half: value = k 2^-24
    const std::uint32_t full = m | 0x800000u;  // 1.m as an integer, times 2^(e - 23)
    const int shift = -1 - e;                  // k = full >> (23 - (e + 24))
    if (full & ((1u << shift) - 1u)) return false;
    h = (std::uint16_t)(sign | (full >> shift));
    return true;
  }
  return false;
}

// Half copies of `a` appended to `out` where every entry is exactly a half; the offset into `out`, or -1.
long append_halves(const std::vector<float>& a, std::vector<std::uint16_t>& out) {
  const size_t start = out.size();
  out.resize(start + a.size());
  for (size_t i = 0; i < a.size(); ++i)
    if (!exact_half(a[i], out[start + i])) {
      out.resize(start);
      return -1;
    }
  return (long)start;
}

void check_size(const std::vector<float>& a, long n, const char* name) {
  if ((long)a.size() != n)
    throw std::invalid_argument(std::string("OneStepForward: ") + name + " has " + std::to_string(a.size()) +
                                " entries, expected " + std::to_string(n));
}

#if defined(MORPHIK_ONESTEP_HAS_avx2) || defined(MORPHIK_ONESTEP_HAS_avx512)
// F16C (half <-> float conversion), which every AVX2 CPU has but __builtin_cpu_supports does not name: CPUID 1, ECX 29.
bool cpu_has_f16c() {
  unsigned a = 0, b = 0, c = 0, d = 0;
  return __get_cpuid(1, &a, &b, &c, &d) && (c & bit_F16C);
}
#endif

// Whether `isa`'s kernels are compiled in and this CPU (and OS) runs them.
bool cpu_runs(const std::string& isa) {
  if (isa == "generic") return true;
#if defined(MORPHIK_ONESTEP_HAS_avx2) || defined(MORPHIK_ONESTEP_HAS_avx512)
  __builtin_cpu_init();
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && cpu_has_f16c();
#endif
#if defined(MORPHIK_ONESTEP_HAS_avx2)
  if (isa == "avx2") return avx2;
#endif
#if defined(MORPHIK_ONESTEP_HAS_avx512)
  if (isa == "avx512")
    return avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
           __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vnni");
#endif
  return false;
}

onestep_detail::Kernels kernels_of(const std::string& isa) {
#if defined(MORPHIK_ONESTEP_HAS_avx512)
  if (isa == "avx512") return onestep_detail::kernels_avx512();
#endif
#if defined(MORPHIK_ONESTEP_HAS_avx2)
  if (isa == "avx2") return onestep_detail::kernels_avx2();
#endif
  (void)isa;
  return onestep_detail::kernels_generic();
}

}  // namespace

std::vector<std::string> OneStepForward::available_isas() {
  std::vector<std::string> out;
  for (const char* isa : {"generic", "avx2", "avx512"})
    if (cpu_runs(isa)) out.push_back(isa);
  return out;
}

// int8 copies of the row-major (in, out) matrix `a` appended to `q`, one scale per output column appended to
// `scale` (max |column| / 127; 1 for a zero column): the offsets into both.
std::pair<long, long> append_int8(const std::vector<float>& a, long out, std::vector<std::int8_t>& q,
                                  std::vector<float>& scale) {
  const long in = out > 0 ? (long)a.size() / out : 0;
  const long q0 = (long)q.size(), s0 = (long)scale.size();
  scale.resize(s0 + out);
  for (long j = 0; j < out; ++j) {
    float m = 0.0f;
    for (long i = 0; i < in; ++i) m = std::max(m, std::abs(a[i * out + j]));
    scale[s0 + j] = m > 0.0f ? m / 127.0f : 1.0f;
  }
  q.resize(q0 + a.size());
  for (long i = 0; i < in; ++i)
    for (long j = 0; j < out; ++j)
      q[q0 + i * out + j] = (std::int8_t)std::lround(std::max(-127.0f, std::min(127.0f, a[i * out + j] / scale[s0 + j])));
  return {q0, s0};
}

OneStepForward::OneStepForward(OneStepWeights w, const std::string& isa, bool int8) : w_(std::move(w)) {
  const OneStepSizes& s = w_.size;
  if (s.n_heads < 1 || s.d < 1 || s.d % s.n_heads != 0)
    throw std::invalid_argument("OneStepForward: n_heads must divide d_model");
  if (s.layers < 0 || s.ff < 0 || s.keys < 0 || s.cond < 0 || s.width < 0 || s.blocks < 0 || s.mlp < 0 ||
      s.n_max < 0)
    throw std::invalid_argument("OneStepForward: sizes must be >= 0");
  const long d = s.d, L = s.layers, ff = s.ff, K = s.keys, C = s.cond, W = s.width, nb = s.blocks, m = s.mlp,
             n = s.n_max, nm = s.n_mod();
  check_size(w_.query_w, 9 * d, "query_w");
  check_size(w_.query_b, d, "query_b");
  check_size(w_.norm1_w, L * d, "norm1_w");
  check_size(w_.norm1_b, L * d, "norm1_b");
  check_size(w_.in_proj_w, L * d * 3 * d, "in_proj_w");
  check_size(w_.in_proj_b, L * 3 * d, "in_proj_b");
  check_size(w_.out_proj_w, L * d * d, "out_proj_w");
  check_size(w_.out_proj_b, L * d, "out_proj_b");
  check_size(w_.norm2_w, L * d, "norm2_w");
  check_size(w_.norm2_b, L * d, "norm2_b");
  check_size(w_.linear1_w, L * d * ff, "linear1_w");
  check_size(w_.linear1_b, L * ff, "linear1_b");
  check_size(w_.linear2_w, L * ff * d, "linear2_w");
  check_size(w_.linear2_b, L * d, "linear2_b");
  check_size(w_.keys, L * K * d, "keys");
  check_size(w_.values, L * K * d, "values");
  check_size(w_.key_bias, K, "key_bias");
  check_size(w_.norm_w, d, "norm_w");
  check_size(w_.norm_b, d, "norm_b");
  check_size(w_.cond_w, d * C, "cond_w");
  check_size(w_.cond_part, C, "cond_part");
  check_size(w_.ada_w, C * nm, "ada_w");
  check_size(w_.ada_b, nm, "ada_b");
  check_size(w_.x_w, n * W, "x_w");
  check_size(w_.x_b, W, "x_b");
  check_size(w_.mlp1_w, nb * W * m, "mlp1_w");
  check_size(w_.mlp1_b, nb * m, "mlp1_b");
  check_size(w_.mlp2_w, nb * m * W, "mlp2_w");
  check_size(w_.mlp2_b, nb * W, "mlp2_b");
  check_size(w_.out_w, W * n, "out_w");
  check_size(w_.out_b, n, "out_b");
  check_size(w_.mask, n, "mask");

  std::string chosen = isa;
  if (isa == "auto") {
    chosen = available_isas().back();
  } else {
    const auto av = available_isas();
    if (std::find(av.begin(), av.end(), isa) == av.end()) {
      std::string names;
      for (const auto& a : av) names += (names.empty() ? "" : ", ") + a;
      throw std::invalid_argument("OneStepForward: isa '" + isa + "' is not available here (auto, " + names + ")");
    }
  }
  k_ = kernels_of(chosen);
  v_ = onestep_detail::View{s,
                            w_.query_w.data(), w_.query_b.data(), w_.norm1_w.data(), w_.norm1_b.data(),
                            w_.in_proj_w.data(), w_.in_proj_b.data(), w_.out_proj_w.data(), w_.out_proj_b.data(),
                            w_.norm2_w.data(), w_.norm2_b.data(), w_.linear1_w.data(), w_.linear1_b.data(),
                            w_.linear2_w.data(), w_.linear2_b.data(), w_.keys.data(), w_.values.data(),
                            w_.key_bias.data(), w_.norm_w.data(), w_.norm_b.data(), w_.cond_w.data(),
                            w_.cond_part.data(), w_.ada_w.data(), w_.ada_b.data(), w_.x_w.data(), w_.x_b.data(),
                            w_.mlp1_w.data(), w_.mlp1_b.data(), w_.mlp2_w.data(), w_.mlp2_b.data(),
                            w_.out_w.data(), w_.out_b.data(), w_.mask.data()};
  if (chosen != "generic") {  // the AVX2 and AVX-512 kernels convert halves in hardware (F16C)
    const std::vector<float>* mats[] = {&w_.in_proj_w, &w_.out_proj_w, &w_.linear1_w, &w_.linear2_w,
                                        &w_.cond_w,    &w_.ada_w,      &w_.mlp1_w,    &w_.mlp2_w};
    long at[8];
    for (int i = 0; i < 8; ++i) at[i] = append_halves(*mats[i], half_);
    auto view = [&](int i) { return at[i] < 0 ? nullptr : half_.data() + at[i]; };  // after the last resize
    v_.in_proj_h = view(0), v_.out_proj_h = view(1), v_.linear1_h = view(2), v_.linear2_h = view(3);
    v_.cond_h = view(4), v_.ada_h = view(5), v_.mlp1_h = view(6), v_.mlp2_h = view(7);
    if (int8) {
      const long d = s.d, L = s.layers, outs[8] = {3 * d, d, s.ff, d, s.cond, s.n_mod(), s.mlp, s.width};
      const long per[8] = {L, L, L, L, 1, 1, s.blocks, s.blocks};  // matrices stacked per layer or block
      std::pair<long, long> q_at[8];
      for (int i = 0; i < 8; ++i) {  // each stacked matrix scaled on its own: per layer / block, per column
        const std::vector<float>& m = *mats[i];
        const long each = per[i] > 0 ? (long)m.size() / per[i] : 0;
        q_at[i] = {(long)q8_.size(), (long)q8_scale_.size()};
        for (long k = 0; k < per[i]; ++k)
          append_int8(std::vector<float>(m.begin() + k * each, m.begin() + (k + 1) * each), outs[i], q8_, q8_scale_);
      }
      // Copies of the int8 matrices with their input rows interleaved in groups of `group` (group row g holds
      // q[group g + r][j] for r < group side by side, for every j), each entry plus `offset`, at the standard
      // copies' offsets plus `at`; a matrix whose input count is not a multiple of `group` has none.
      const long N = (long)q8_.size();
      auto interleave = [&](long group, int offset, long at) {
        q8_.resize(at + N);
        for (int i = 0; i < 8; ++i) {
          const long each = per[i] > 0 ? (long)mats[i]->size() / per[i] : 0, out = outs[i];
          const long in = out > 0 ? each / out : 0;
          if (in % group) continue;
          for (long k = 0; k < per[i]; ++k) {
            const std::int8_t* src = q8_.data() + q_at[i].first + k * each;
            std::int8_t* dst = q8_.data() + at + q_at[i].first + k * each;
            for (long g = 0; g < in / group; ++g)
              for (long j = 0; j < out; ++j)
                for (long r = 0; r < group; ++r)  // the unsigned byte's bit pattern where offset is 128
                  dst[(g * out + j) * group + r] = (std::int8_t)(std::uint8_t)(src[(group * g + r) * out + j] + offset);
          }
        }
      };
      interleave(2, 0, N);  // pairs: the one-row AVX2 kernel (vpmaddwd)
      v_.q8_pairs = N;
      if (chosen == "avx512") {  // quads offset to unsigned, q + 128 in [1, 255]: the vpdpbusd kernel
        interleave(4, 128, 2 * N);
        v_.q8_quads = 2 * N;
      }
      auto qv = [&](int i) { return q8_.data() + q_at[i].first; };
      auto sv = [&](int i) { return q8_scale_.data() + q_at[i].second; };
      v_.in_proj_q = qv(0), v_.out_proj_q = qv(1), v_.linear1_q = qv(2), v_.linear2_q = qv(3);
      v_.cond_q = qv(4), v_.ada_q = qv(5), v_.mlp1_q = qv(6), v_.mlp2_q = qv(7);
      v_.in_proj_s = sv(0), v_.out_proj_s = sv(1), v_.linear1_s = sv(2), v_.linear2_s = sv(3);
      v_.cond_s = sv(4), v_.ada_s = sv(5), v_.mlp1_s = sv(6), v_.mlp2_s = sv(7);
    }
  }
}

void OneStepForward::modulation(const double* Tc, long B, float* ada, int threads) const {
  const long n_mod = w_.size.n_mod();
  const long chunks = (B + kTargetsPerChunk - 1) / kTargetsPerChunk;
  parallel_for(chunks, [&](long c) {
    const long b0 = c * kTargetsPerChunk, b1 = std::min(B, b0 + kTargetsPerChunk);
    k_.modulation(v_, Tc + 16 * b0, b1 - b0, ada + b0 * n_mod);
  }, std::max(1L, kMinTargetsPerThread / kTargetsPerChunk), threads);
}

void OneStepForward::forward(const double* Tc, const float* z, long B, long S, float* out, int threads) const {
  if (B <= 0 || S <= 0) return;
  const long rows = B * S;
  Scratch<float, 0> ada((size_t)B * w_.size.n_mod());  // kept per thread: a warm small call allocates nothing
  modulation(Tc, B, ada.data(), threads);
  const long chunks = (rows + kRowsPerChunk - 1) / kRowsPerChunk;
  parallel_for(chunks, [&](long c) {
    const long r0 = c * kRowsPerChunk, r1 = std::min(rows, r0 + kRowsPerChunk);
    k_.head(v_, ada.data(), S, r0, r1, z, out);
  }, std::max(1L, kMinRowsPerThread / kRowsPerChunk), threads);
}

}  // namespace morphik
