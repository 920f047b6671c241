// The one-step network's kernels in Eigen. This file is compiled once per instruction set: MORPHIK_ISA names
// the variant (generic, avx2, avx512) and the build renames Eigen's namespace per variant (-DEigen=Eigen_<isa>),
// so that the variants' inline Eigen code, built with different instruction sets, never merges at link time.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"  // GCC 12 on the AVX-512 intrinsics Eigen inlines
#endif
#include <Eigen/Core>
#include <unsupported/Eigen/SpecialFunctions>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__F16C__) && defined(__FMA__)
#include <immintrin.h>
#endif

#include "morphik/onestep.hpp"

#ifndef MORPHIK_ISA
#define MORPHIK_ISA generic
#endif
#define MORPHIK_CAT2(a, b) a##b
#define MORPHIK_CAT(a, b) MORPHIK_CAT2(a, b)
#define MORPHIK_STR2(a) #a
#define MORPHIK_STR(a) MORPHIK_STR2(a)

namespace morphik {
namespace onestep_detail {
namespace MORPHIK_ISA {
namespace {

using MatF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowF = Eigen::Matrix<float, 1, Eigen::Dynamic>;
using CMap = Eigen::Map<const MatF>;
using CRow = Eigen::Map<const RowF>;

// LayerNorm of each row, in place: (x - mean) / sqrt(var + eps), var the mean squared deviation.
void layer_norm(MatF& x, float eps) {
  const float inv_n = 1.0f / (float)x.cols();
  for (Eigen::Index r = 0; r < x.rows(); ++r) {
    auto row = x.row(r);
    const float mu = row.sum() * inv_n;
    row.array() -= mu;
    const float var = row.squaredNorm() * inv_n;
    row /= std::sqrt(var + eps);
  }
}

void layer_norm(MatF& x, const float* g, const float* b, float eps) {
  layer_norm(x, eps);
  x.array().rowwise() *= CRow(g, x.cols()).array();
  x.rowwise() += CRow(b, x.cols());
}

constexpr Eigen::Index kHalfRows = 8;  // at most this many rows read the half weights (a matrix-vector product)

#if defined(__F16C__) && defined(__FMA__)
// out = x W + b with W (in, out) row-major as halves; x has at most kHalfRows rows, in % 4 == 0, n_out % 8 == 0.
// W streams through once, four of its rows at a time, each 8 columns converted once for every row of x.
void linear_half(const MatF& x, const std::uint16_t* w, const float* b, Eigen::Index n_out, MatF& out) {
  const Eigen::Index R = x.rows(), in = x.cols();
  out.resize(R, n_out);
  for (Eigen::Index r = 0; r < R; ++r) std::copy(b, b + n_out, out.data() + r * n_out);
  for (Eigen::Index i = 0; i < in; i += 4) {
    const std::uint16_t* w0 = w + i * n_out;
    for (Eigen::Index j = 0; j < n_out; j += 8) {
      const __m256 a0 = _mm256_cvtph_ps(_mm_loadu_si128((const __m128i*)(w0 + j)));
      const __m256 a1 = _mm256_cvtph_ps(_mm_loadu_si128((const __m128i*)(w0 + n_out + j)));
      const __m256 a2 = _mm256_cvtph_ps(_mm_loadu_si128((const __m128i*)(w0 + 2 * n_out + j)));
      const __m256 a3 = _mm256_cvtph_ps(_mm_loadu_si128((const __m128i*)(w0 + 3 * n_out + j)));
      for (Eigen::Index r = 0; r < R; ++r) {
        const float* xr = x.data() + r * in + i;
        float* o = out.data() + r * n_out + j;
        __m256 acc = _mm256_loadu_ps(o);
        acc = _mm256_fmadd_ps(_mm256_set1_ps(xr[0]), a0, acc);
        acc = _mm256_fmadd_ps(_mm256_set1_ps(xr[1]), a1, acc);
        acc = _mm256_fmadd_ps(_mm256_set1_ps(xr[2]), a2, acc);
        acc = _mm256_fmadd_ps(_mm256_set1_ps(xr[3]), a3, acc);
        _mm256_storeu_ps(o, acc);
      }
    }
  }
}

inline __m256 widen8(const std::int8_t* p) {  // 8 int8 -> 8 floats
  return _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64((const __m128i*)p)));
}

// Outputs [j0, j1) of R rows, in blocks of 8 * JB, with R * JB accumulators in registers (at most 12 of the 16
// ymm), so the FMAs run as independent chains rather than one chain through `out` in memory. Every output sums
// over the inputs in order with one FMA each, whatever R and JB: the same results, bit for bit, for any split.
template <int R, int JB>
void linear_int8_block(const float* x, Eigen::Index in, const std::int8_t* q, const float* scale, const float* b,
                       Eigen::Index n_out, float* o, Eigen::Index j0, Eigen::Index j1) {
  for (Eigen::Index j = j0; j < j1; j += 8 * JB) {
    __m256 acc[R][JB];
    for (int r = 0; r < R; ++r)
      for (int k = 0; k < JB; ++k) acc[r][k] = _mm256_setzero_ps();
    const std::int8_t* p = q + j;
    for (Eigen::Index i = 0; i < in; ++i, p += n_out) {
      if constexpr (R == 1) {  // widened as used: JB weights kept beside JB accumulators would spill
        const __m256 xi = _mm256_set1_ps(x[i]);
        for (int k = 0; k < JB; ++k) acc[0][k] = _mm256_fmadd_ps(xi, widen8(p + 8 * k), acc[0][k]);
      } else {  // each weight widened once for the R rows
        __m256 w[JB];
        for (int k = 0; k < JB; ++k) w[k] = widen8(p + 8 * k);
        for (int r = 0; r < R; ++r) {
          const __m256 xi = _mm256_set1_ps(x[r * in + i]);
          for (int k = 0; k < JB; ++k) acc[r][k] = _mm256_fmadd_ps(xi, w[k], acc[r][k]);
        }
      }
    }
    for (int r = 0; r < R; ++r)
      for (int k = 0; k < JB; ++k)
        _mm256_storeu_ps(o + r * n_out + j + 8 * k, _mm256_fmadd_ps(acc[r][k], _mm256_loadu_ps(scale + j + 8 * k),
                                                                    _mm256_loadu_ps(b + j + 8 * k)));
  }
}

// R rows, all outputs: blocks of 16 where they fit in registers and divide n_out, else of 8.
template <int R>
void linear_int8_rows(const float* x, Eigen::Index in, const std::int8_t* q, const float* scale, const float* b,
                      Eigen::Index n_out, float* o) {
  if (R <= 6 && n_out % 16 == 0)
    linear_int8_block<R, 2>(x, in, q, scale, b, n_out, o, 0, n_out);
  else
    linear_int8_block<R, 1>(x, in, q, scale, b, n_out, o, 0, n_out);
}

// One row, outputs [j0, j1) in blocks of 8 * JB: x rounded to 16-bit integers on a scale of its own (its largest
// entry to +-32767, or less where `in` products could overflow 32 bits: ~100x finer than the weights' int8
// rounding), weights `q2` in the pair-interleaved layout (View::q8_pairs), so that one 16-bit multiply-add
// (vpmaddwd) takes two inputs for 8 outputs, summed exactly in 32-bit integers, with no widening to float.
template <int JB>
void linear_int16x_block(const std::int16_t* xq, float sx, Eigen::Index in, const std::int8_t* q2, const float* scale,
                         const float* b, Eigen::Index n_out, float* o, Eigen::Index j0, Eigen::Index j1) {
  const __m256 vsx = _mm256_set1_ps(sx);
  for (Eigen::Index j = j0; j < j1; j += 8 * JB) {
    __m256i acc[JB];
    for (int k = 0; k < JB; ++k) acc[k] = _mm256_setzero_si256();
    const std::int8_t* p = q2 + 2 * j;
    for (Eigen::Index i = 0; i < in; i += 2, p += 2 * n_out) {
      std::int32_t pair;
      std::memcpy(&pair, xq + i, sizeof pair);
      const __m256i xi = _mm256_set1_epi32(pair);
      for (int k = 0; k < JB; ++k)
        acc[k] = _mm256_add_epi32(
            acc[k], _mm256_madd_epi16(xi, _mm256_cvtepi8_epi16(_mm_loadu_si128((const __m128i*)(p + 16 * k)))));
    }
    for (int k = 0; k < JB; ++k)
      _mm256_storeu_ps(o + j + 8 * k, _mm256_fmadd_ps(_mm256_cvtepi32_ps(acc[k]),
                                                      _mm256_mul_ps(vsx, _mm256_loadu_ps(scale + j + 8 * k)),
                                                      _mm256_loadu_ps(b + j + 8 * k)));
  }
}

constexpr Eigen::Index kMaxPairedInputs = 4096;

// One row x (in) rounded to 16-bit integers xq on a scale of its own: its largest entry to +-L, L at most 32767
// and small enough that `in` products with int8 weights sum within 32 bits. Returns the scale (x ~ xq * scale).
float quantize_row(const float* x, Eigen::Index in, std::int16_t* xq) {
  const Eigen::Index in8 = in / 8 * 8;
  const __m256 sign = _mm256_set1_ps(-0.0f);
  __m256 vm = _mm256_setzero_ps();
  for (Eigen::Index i = 0; i < in8; i += 8) vm = _mm256_max_ps(vm, _mm256_andnot_ps(sign, _mm256_loadu_ps(x + i)));
  float lanes[8];
  _mm256_storeu_ps(lanes, vm);
  float m = 0.0f;
  for (float v : lanes) m = std::max(m, v);
  for (Eigen::Index i = in8; i < in; ++i) m = std::max(m, std::abs(x[i]));
  // |sum| <= in * 127 * L < 2^31
  const float L = std::min(32767.0f, std::floor(2147483647.0f / (127.0f * (float)in)));
  const float inv = m > 0.0f ? L / m : 0.0f;
  const __m256 vinv = _mm256_set1_ps(inv);
  for (Eigen::Index i = 0; i < in8; i += 8) {  // rounded to nearest (even), as lrint
    const __m256i v = _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_loadu_ps(x + i), vinv));
    _mm_storeu_si128((__m128i*)(xq + i), _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1)));
  }
  for (Eigen::Index i = in8; i < in; ++i) xq[i] = (std::int16_t)_mm_cvtss_si32(_mm_set_ss(x[i] * inv));
  return m > 0.0f ? m / L : 0.0f;
}

#if defined(__AVX512VNNI__) && defined(__AVX512BW__)
// One row x (in) rounded to 8-bit integers xq on a scale of its own (its largest entry to +-127, nearest even),
// with the sum of those integers in *sum. Returns the scale (x ~ xq * scale); in a multiple of 4.
float quantize_row8(const float* x, Eigen::Index in, std::int8_t* xq, std::int32_t* sum) {
  const Eigen::Index in16 = in / 16 * 16;
  __m512 vm = _mm512_setzero_ps();
  for (Eigen::Index i = 0; i < in16; i += 16) vm = _mm512_max_ps(vm, _mm512_abs_ps(_mm512_loadu_ps(x + i)));
  float m = _mm512_reduce_max_ps(vm);
  for (Eigen::Index i = in16; i < in; ++i) m = std::max(m, std::abs(x[i]));
  const float inv = m > 0.0f ? 127.0f / m : 0.0f;
  const __m512 vinv = _mm512_set1_ps(inv);
  __m512i vs = _mm512_setzero_si512();
  for (Eigen::Index i = 0; i < in16; i += 16) {  // rounded to nearest (even), as lrint
    const __m512i v = _mm512_cvtps_epi32(_mm512_mul_ps(_mm512_loadu_ps(x + i), vinv));
    vs = _mm512_add_epi32(vs, v);
    _mm_storeu_si128((__m128i*)(xq + i), _mm512_cvtsepi32_epi8(v));
  }
  std::int32_t s = _mm512_reduce_add_epi32(vs);
  for (Eigen::Index i = in16; i < in; ++i) {
    xq[i] = (std::int8_t)_mm_cvtss_si32(_mm_set_ss(x[i] * inv));
    s += xq[i];
  }
  *sum = s;
  return m > 0.0f ? m / 127.0f : 0.0f;
}

// Outputs [j0, j1) of R rows in blocks of 16 * JB: 8-bit inputs xq (quantize_row8) times the weights in the
// quad-interleaved layout (View::q8_quads: quad row g holds q[4g..4g+3][j] + 128 side by side, unsigned), so one
// vpdpbusd takes four inputs of a row for 16 outputs (64 products summed exactly into 32-bit lanes), twice the
// products per instruction of vpdpwssd. The +128 adds 128 * (the row's integer sum) to every output, subtracted
// before scaling: the sums are exact integers, sum_i xq[i] q[i][j].
template <int R, int JB>
void linear_int8x_vnni(const std::int8_t* xq, const std::int32_t* xsum, const float* sx, Eigen::Index in,
                       const std::uint8_t* q4, const float* scale, const float* b, Eigen::Index n_out, float* o,
                       Eigen::Index j0, Eigen::Index j1) {
  for (Eigen::Index j = j0; j < j1; j += 16 * JB) {
    __m512i acc[R][JB];
    for (int r = 0; r < R; ++r)
      for (int k = 0; k < JB; ++k) acc[r][k] = _mm512_setzero_si512();
    const std::uint8_t* p = q4 + 4 * j;
    for (Eigen::Index i = 0; i < in; i += 4, p += 4 * n_out) {
      __m512i w[JB];
      for (int k = 0; k < JB; ++k) w[k] = _mm512_loadu_si512((const void*)(p + 64 * k));
      for (int r = 0; r < R; ++r) {
        std::int32_t quad;
        std::memcpy(&quad, xq + r * in + i, sizeof quad);
        const __m512i xi = _mm512_set1_epi32(quad);
        for (int k = 0; k < JB; ++k) acc[r][k] = _mm512_dpbusd_epi32(acc[r][k], w[k], xi);
      }
    }
    for (int r = 0; r < R; ++r) {
      const __m512 vsx = _mm512_set1_ps(sx[r]);
      const __m512i offset = _mm512_set1_epi32(128 * xsum[r]);
      for (int k = 0; k < JB; ++k)
        _mm512_storeu_ps(o + r * n_out + j + 16 * k,
                         _mm512_fmadd_ps(_mm512_cvtepi32_ps(_mm512_sub_epi32(acc[r][k], offset)),
                                         _mm512_mul_ps(vsx, _mm512_loadu_ps(scale + j + 16 * k)),
                                         _mm512_loadu_ps(b + j + 16 * k)));
    }
  }
}

// out = x W + b for R rows (at most 8), each rounded to 8 bits on its own scale; in a multiple of 4 and at most
// kMaxPairedInputs, n_out a multiple of 16.
template <int R>
void linear_int8x_rows(const float* x, Eigen::Index in, const std::uint8_t* q4, const float* scale, const float* b,
                       Eigen::Index n_out, float* o) {
  std::int8_t xq[R * kMaxPairedInputs];
  std::int32_t xsum[R];
  float sx[R];
  for (int r = 0; r < R; ++r) sx[r] = quantize_row8(x + r * in, in, xq + r * in, xsum + r);
  const Eigen::Index j64 = n_out / 64 * 64, j32 = n_out / 32 * 32;
  if constexpr (R == 1) {  // one row: four accumulators per pass, so the vpdpbusd chains overlap
    linear_int8x_vnni<1, 4>(xq, xsum, sx, in, q4, scale, b, n_out, o, 0, j64);
    linear_int8x_vnni<1, 1>(xq, xsum, sx, in, q4, scale, b, n_out, o, j64, n_out);
  } else {
    linear_int8x_vnni<R, 2>(xq, xsum, sx, in, q4, scale, b, n_out, o, 0, j32);
    linear_int8x_vnni<R, 1>(xq, xsum, sx, in, q4, scale, b, n_out, o, j32, n_out);
  }
}

// out = x W + b for any number of rows through linear_int8x_rows: blocks of 8 rows, then the rest in one call.
// Each row's results do not depend on the rows beside it (its own scale, exact integer sums).
void linear_int8x_batch(const float* x, Eigen::Index R, Eigen::Index in, const std::uint8_t* q4, const float* scale,
                        const float* b, Eigen::Index n_out, float* o) {
  Eigen::Index r = 0;
  for (; r + 8 <= R; r += 8) linear_int8x_rows<8>(x + r * in, in, q4, scale, b, n_out, o + r * n_out);
  x += r * in, o += r * n_out;
  switch (R - r) {
    case 1: return linear_int8x_rows<1>(x, in, q4, scale, b, n_out, o);
    case 2: return linear_int8x_rows<2>(x, in, q4, scale, b, n_out, o);
    case 3: return linear_int8x_rows<3>(x, in, q4, scale, b, n_out, o);
    case 4: return linear_int8x_rows<4>(x, in, q4, scale, b, n_out, o);
    case 5: return linear_int8x_rows<5>(x, in, q4, scale, b, n_out, o);
    case 6: return linear_int8x_rows<6>(x, in, q4, scale, b, n_out, o);
    case 7: return linear_int8x_rows<7>(x, in, q4, scale, b, n_out, o);
    default: return;  // none left
  }
}
#endif

// out = x W + b for one row x (1, in), in even and at most kMaxPairedInputs, through linear_int16x_block (AVX2;
// with VNNI, `linear` takes every matrix of 4k inputs and 16k outputs to linear_int8x_batch before it gets here).
void linear_int16x(const float* x, Eigen::Index in, const std::int8_t* q2, const float* scale, const float* b,
                   Eigen::Index n_out, float* o) {
  std::int16_t xq[kMaxPairedInputs];
  const float sx = quantize_row(x, in, xq);
  const Eigen::Index j64 = n_out / 64 * 64;
  linear_int16x_block<8>(xq, sx, in, q2, scale, b, n_out, o, 0, j64);
  linear_int16x_block<1>(xq, sx, in, q2, scale, b, n_out, o, j64, n_out);
}

// out = x W + b with W (in, out) row-major as int8 q and per-column scales, any number of rows, n_out a multiple
// of 8 (linear's rule). One row (a single target's encoder pass and modulation) takes 64 outputs per block: one
// cache line of int8 per input row, eight accumulators. More rows go six at a time (two 8-column blocks each in
// registers, each weight widened once for the six), the rest in one call. Each row sums its inputs in order with
// one FMA each, so its results do not depend on the rows beside it.
void linear_int8(const MatF& x, const std::int8_t* q, const float* scale, const float* b, Eigen::Index n_out,
                 MatF& out, std::ptrdiff_t pairs) {
  const Eigen::Index R = x.rows(), in = x.cols();
  out.resize(R, n_out);
  const float* xd = x.data();
  float* od = out.data();
  if (R == 1 && pairs != 0 && in % 2 == 0 && in <= kMaxPairedInputs)
    return linear_int16x(xd, in, q + pairs, scale, b, n_out, od);
  if (R == 1) {
    const Eigen::Index j64 = n_out / 64 * 64;
    linear_int8_block<1, 8>(xd, in, q, scale, b, n_out, od, 0, j64);
    return linear_int8_block<1, 1>(xd, in, q, scale, b, n_out, od, j64, n_out);
  }
  Eigen::Index r = 0;
  for (; r + 6 <= R; r += 6) linear_int8_rows<6>(xd + r * in, in, q, scale, b, n_out, od + r * n_out);
  xd += r * in, od += r * n_out;
  switch (R - r) {
    case 1: return linear_int8_rows<1>(xd, in, q, scale, b, n_out, od);
    case 2: return linear_int8_rows<2>(xd, in, q, scale, b, n_out, od);
    case 3: return linear_int8_rows<3>(xd, in, q, scale, b, n_out, od);
    case 4: return linear_int8_rows<4>(xd, in, q, scale, b, n_out, od);
    case 5: return linear_int8_rows<5>(xd, in, q, scale, b, n_out, od);
    default: return;  // none left (or an empty batch)
  }
}
#endif

// A matrix of the View in every form it is kept: float32, and where set, halves or int8 with column scales.
struct Mat {
  const float* w;
  const std::uint16_t* h = nullptr;
  const std::int8_t* q = nullptr;
  const float* scale = nullptr;
  std::ptrdiff_t pairs = 0;  // View::q8_pairs
  std::ptrdiff_t quads = 0;  // View::q8_quads
};

// Matrix k of a stack (layer or block k) of (in, out) matrices, each form offset.
Mat stacked(const float* w, const std::uint16_t* h, const std::int8_t* q, const float* scale, long k, long in,
            long out, const View& v) {
  return Mat{w + k * in * out, h ? h + k * in * out : nullptr, q ? q + k * in * out : nullptr,
             scale ? scale + k * out : nullptr, v.q8_pairs, v.q8_quads};
}

// out = x W + b, W (in, out) row-major; any number of rows reads the int8 form and a few rows the half form,
// where the View has them
void linear(const MatF& x, const Mat& m, const float* b, Eigen::Index n_out, MatF& out) {
#if defined(__AVX512VNNI__) && defined(__AVX512BW__)
  // int8 weights in quads: every row count, each row rounded to 8 bits (VNNI beats float32 GEMM at any size); other
  // shapes take the AVX2 rule below
  if (m.q && m.quads != 0 && x.cols() % 4 == 0 && x.cols() <= kMaxPairedInputs && n_out % 16 == 0) {
    out.resize(x.rows(), n_out);
    return linear_int8x_batch(x.data(), x.rows(), x.cols(), reinterpret_cast<const std::uint8_t*>(m.q + m.quads),
                              m.scale, b, n_out, out.data());
  }
#endif
#if defined(__F16C__) && defined(__FMA__)
  if (m.q && x.cols() % 4 == 0 && n_out % 8 == 0) return linear_int8(x, m.q, m.scale, b, n_out, out, m.pairs);
  if (m.h && x.rows() <= kHalfRows && x.cols() % 4 == 0 && n_out % 8 == 0) return linear_half(x, m.h, b, n_out, out);
#endif
  const float* w = m.w;
  out.noalias() = x * CMap(w, x.cols(), n_out);
  out.rowwise() += CRow(b, n_out);
}

void gelu_exact(MatF& x) {  // 0.5 x (1 + erf(x / sqrt 2)), torch's F.gelu; Eigen's vectorised float erf
  const float c = (float)(1.0 / std::sqrt(2.0));
  auto a = x.array();
  a = 0.5f * a * (1.0f + (a * c).erf());
}

void gelu_tanh(MatF& x) {  // 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3))), GELU(approximate="tanh")
  const float c = (float)std::sqrt(2.0 / 3.14159265358979323846);
  auto a = x.array();
  a = 0.5f * a * (1.0f + (c * (a + 0.044715f * a * a * a)).tanh());
}

void modulation(const View& w, const double* Tc, long nb, float* ada_out) {
  const OneStepSizes& s = w.s;
  const int d = s.d, dh = s.dh(), h = s.n_heads, K = s.keys, ff = s.ff;
  const float scale = 1.0f / std::sqrt((float)dh);
  // query token input: position, then the first two rotation columns one after the other (rotation_6d)
  static const int kFeature[9] = {3, 7, 11, 0, 4, 8, 1, 5, 9};
  // scratch kept per thread: a warm call of the same size allocates nothing (Eigen resizes to an equal size
  // in place)
  thread_local MatF feat, x, y, a, f, att, pre, ada_m;
  thread_local RowF sc;
  feat.resize(nb, 9);
  for (long b = 0; b < nb; ++b)
    for (int k = 0; k < 9; ++k) feat(b, k) = (float)Tc[16 * b + kFeature[k]];
  att.resize(nb, d);
  linear(feat, Mat{w.query_w}, w.query_b, d, x);  // (nb, d)
  const CRow key_bias(w.key_bias, K);
  sc.resize(K);
  for (int l = 0; l < s.layers; ++l) {
    a = x;
    layer_norm(a, w.norm1_w + l * d, w.norm1_b + l * d, 1e-5f);
    // (nb, 3d): q | k | v
    linear(a, stacked(w.in_proj_w, w.in_proj_h, w.in_proj_q, w.in_proj_s, l, d, 3 * d, w), w.in_proj_b + l * 3 * d, 3 * d, y);
    for (long b = 0; b < nb; ++b) {
      for (int j = 0; j < h; ++j) {
        const long kv = ((long)l * h + j) * K * dh;
        const CMap Kc(w.keys + kv, K, dh), Vc(w.values + kv, K, dh);
        const auto q = y.row(b).segment(j * dh, dh);
        const auto k = y.row(b).segment(d + j * dh, dh);
        const auto v = y.row(b).segment(2 * d + j * dh, dh);
        sc.noalias() = q * Kc.transpose();
        sc = sc * scale + key_bias;                 // padded robot tokens: -inf
        const float sq = q.dot(k) * scale;          // the query's own key
        const float m = K > 0 ? std::max(sc.maxCoeff(), sq) : sq;
        sc = (sc.array() - m).exp().matrix();
        const float eq = std::exp(sq - m);
        auto o = att.row(b).segment(j * dh, dh);
        o.noalias() = sc * Vc;
        o = (o + eq * v) / (sc.sum() + eq);
      }
    }
    linear(att, stacked(w.out_proj_w, w.out_proj_h, w.out_proj_q, w.out_proj_s, l, d, d, w), w.out_proj_b + l * d, d, a);
    x += a;
    a = x;
    layer_norm(a, w.norm2_w + l * d, w.norm2_b + l * d, 1e-5f);
    linear(a, stacked(w.linear1_w, w.linear1_h, w.linear1_q, w.linear1_s, l, d, ff, w), w.linear1_b + l * ff, ff, f);
    gelu_exact(f);
    linear(f, stacked(w.linear2_w, w.linear2_h, w.linear2_q, w.linear2_s, l, ff, d, w), w.linear2_b + l * d, d, a);
    x += a;
  }
  layer_norm(x, w.norm_w, w.norm_b, 1e-5f);
  linear(x, Mat{w.cond_w, w.cond_h, w.cond_q, w.cond_s, w.q8_pairs, w.q8_quads}, w.cond_part, s.cond, pre);
  pre.array() = pre.array() / (1.0f + (-pre.array()).exp());  // SiLU
  linear(pre, Mat{w.ada_w, w.ada_h, w.ada_q, w.ada_s, w.q8_pairs, w.q8_quads}, w.ada_b, s.n_mod(), ada_m);
  Eigen::Map<MatF>(ada_out, nb, s.n_mod()) = ada_m;
}

void head(const View& w, const float* ada_all, long S, long r0, long r1, const float* z, float* out_all) {
  const OneStepSizes& s = w.s;
  const long R = r1 - r0, W = s.width, n_max = s.n_max, n_mod = s.n_mod();
  const CRow mask(w.mask, n_max);
  thread_local MatF zm, hid, y, a, dlt;  // per-thread scratch, as in modulation
  zm = CMap(z + r0 * n_max, R, n_max);
  zm.array().rowwise() *= mask.array();
  linear(zm, Mat{w.x_w}, w.x_b, W, hid);  // (R, W)
  // y = LN(hid) (1 + scale) + shift with the chunks [shift, scale] at offset o of each row's target
  auto modulate = [&](long o) {
    y = hid;
    layer_norm(y, 1e-6f);
    for (long r = 0; r < R; ++r) {
      const float* m = ada_all + ((r0 + r) / S) * n_mod + o;
      y.row(r).array() = y.row(r).array() * (1.0f + CRow(m + W, W).array()) + CRow(m, W).array();
    }
  };
  for (int i = 0; i < s.blocks; ++i) {
    const long o = 3L * i * W;
    modulate(o);
    linear(y, stacked(w.mlp1_w, w.mlp1_h, w.mlp1_q, w.mlp1_s, i, W, s.mlp, w), w.mlp1_b + (long)i * s.mlp, s.mlp, a);
    gelu_tanh(a);
    linear(a, stacked(w.mlp2_w, w.mlp2_h, w.mlp2_q, w.mlp2_s, i, s.mlp, W, w), w.mlp2_b + (long)i * W, W, dlt);
    for (long r = 0; r < R; ++r) {  // hid += gate * mlp
      const float* gate = ada_all + ((r0 + r) / S) * n_mod + o + 2 * W;
      hid.row(r).array() += CRow(gate, W).array() * dlt.row(r).array();
    }
  }
  modulate(3L * s.blocks * W);
  Eigen::Map<MatF> out(out_all + r0 * n_max, R, n_max);
  out.noalias() = y * CMap(w.out_w, W, n_max);
  out.rowwise() += CRow(w.out_b, n_max);
  out += zm;
  out.array().rowwise() *= mask.array();
}

}  // namespace
}  // namespace MORPHIK_ISA

Kernels MORPHIK_CAT(kernels_, MORPHIK_ISA)() {
  return Kernels{MORPHIK_STR(MORPHIK_ISA), &MORPHIK_ISA::modulation, &MORPHIK_ISA::head};
}

}  // namespace onestep_detail
}  // namespace morphik
