// The one-step network's forward pass for one cached robot (python/morphik/onestep.py, `OneStepIK`): the
// query token through the encoder against the robot's cached keys and values, the conditioning and the AdaLN
// modulation, then the AdaLN-Zero MLP head once per noise sample. float32 throughout, computed as
// morphik.fastpath.FastOneStep (NumPy) and the torch model compute it.
//
// The kernels (onestep_kernels.cpp, Eigen) are compiled once per instruction set (generic; on x86-64 also
// AVX2+FMA and AVX-512 with VNNI) and the best one the CPU runs is chosen at construction.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace morphik {

struct OneStepSizes {
  int n_heads = 1;
  int d = 0;       // token width (d_model); head width dh = d / n_heads
  int layers = 0;  // encoder layers
  int ff = 0;      // encoder feed-forward width
  int keys = 0;    // K cached robot tokens (n_max + 1: joints, then the TCP)
  int cond = 0;    // C conditioning width
  int width = 0;   // W head width
  int blocks = 0;  // head blocks
  int mlp = 0;     // head MLP width
  int n_max = 0;   // joint slots
  int dh() const { return d / n_heads; }
  int n_mod() const { return (3 * blocks + 2) * width; }
};

// Row-major float32 arrays; matrices are (in, out), y = x W + b (the transpose of torch's layout). Per-layer
// arrays are stacked on a leading axis of `layers`, per-block arrays on one of `blocks`.
struct OneStepWeights {
  OneStepSizes size;
  std::vector<float> query_w, query_b;        // (9, d), (d): [position (3), 6-D rotation] -> query token
  std::vector<float> norm1_w, norm1_b;        // (L, d)
  std::vector<float> in_proj_w, in_proj_b;    // (L, d, 3d), (L, 3d): columns [q | k | v], heads of dh columns
  std::vector<float> out_proj_w, out_proj_b;  // (L, d, d), (L, d)
  std::vector<float> norm2_w, norm2_b;        // (L, d)
  std::vector<float> linear1_w, linear1_b;    // (L, d, ff), (L, ff)
  std::vector<float> linear2_w, linear2_b;    // (L, ff, d), (L, d)
  std::vector<float> keys, values;            // (L, h, K, dh): the robot tokens' cached keys and values
  std::vector<float> key_bias;                // (K): 0 for a valid robot token, -inf for a padded one
  std::vector<float> norm_w, norm_b;          // (d): final encoder norm
  std::vector<float> cond_w, cond_part;       // (d, C): the query's part of the conditioning; (C): the robot's
  std::vector<float> ada_w, ada_b;            // (C, n_mod), (n_mod)
  std::vector<float> x_w, x_b;                // (n_max, W), (W)
  std::vector<float> mlp1_w, mlp1_b;          // (blocks, W, mlp), (blocks, mlp)
  std::vector<float> mlp2_w, mlp2_b;          // (blocks, mlp, W), (blocks, W)
  std::vector<float> out_w, out_b;            // (W, n_max), (n_max)
  std::vector<float> mask;                    // (n_max): 1 for a joint slot in use, 0 for padding
};

namespace onestep_detail {

// Raw views of OneStepWeights' arrays: what the per-instruction-set kernels read.
struct View {
  OneStepSizes s;
  const float *query_w, *query_b, *norm1_w, *norm1_b, *in_proj_w, *in_proj_b, *out_proj_w, *out_proj_b, *norm2_w,
      *norm2_b, *linear1_w, *linear1_b, *linear2_w, *linear2_b, *keys, *values, *key_bias, *norm_w, *norm_b,
      *cond_w, *cond_part, *ada_w, *ada_b, *x_w, *x_b, *mlp1_w, *mlp1_b, *mlp2_w, *mlp2_b, *out_w, *out_b, *mask;
  // The same matrices as IEEE half floats, or null: set only where every entry is exactly a half (the shipped
  // weights are stored as halves) and the kernels convert in hardware (F16C). A few rows at a time (one target's
  // encoder pass) are memory-bound, and halves read half the bytes; the values, so the results, are unchanged.
  const std::uint16_t *in_proj_h = nullptr, *out_proj_h = nullptr, *linear1_h = nullptr, *linear2_h = nullptr,
                      *cond_h = nullptr, *ada_h = nullptr, *mlp1_h = nullptr, *mlp2_h = nullptr;
  // The same matrices as int8 with one float scale per output column (W[i][j] ~ q[i][j] * scale[j]), or null:
  // set where the forward pass is built with `int8` (the Solver's default). A quarter of float32's bytes, so one
  // target's weights stay in a core's L2 cache; the seeds move by the rounding (tests/test_weights.cpp).
  const std::int8_t *in_proj_q = nullptr, *out_proj_q = nullptr, *linear1_q = nullptr, *linear2_q = nullptr,
                    *cond_q = nullptr, *ada_q = nullptr, *mlp1_q = nullptr, *mlp2_q = nullptr;
  const float *in_proj_s = nullptr, *out_proj_s = nullptr, *linear1_s = nullptr, *linear2_s = nullptr,
              *cond_s = nullptr, *ada_s = nullptr, *mlp1_s = nullptr, *mlp2_s = nullptr;
  // Where set, each int8 matrix has a copy `q8_pairs` entries after it with its input rows interleaved in
  // pairs (pair row p holds q[2p][j], q[2p+1][j] side by side for every j): the one-row kernel's layout.
  std::ptrdiff_t q8_pairs = 0;
  // Where set (the AVX-512 VNNI kernels), also a copy `q8_quads` entries after it with its input rows
  // interleaved in fours and offset to unsigned (quad row g holds q[4g+k][j] + 128 for k = 0..3 side by side,
  // for every j): the layout of the 8-bit-input kernel (vpdpbusd).
  std::ptrdiff_t q8_quads = 0;
};

struct Kernels {
  const char* isa;
  // ada (nb, n_mod) for canonical targets Tc (nb, row-major 4x4)
  void (*modulation)(const View& w, const double* Tc, long nb, float* ada);
  // rows [r0, r1) of the flattened (B*S) samples: out = head(z | ada of target r / S)
  void (*head)(const View& w, const float* ada, long S, long r0, long r1, const float* z, float* out);
};

Kernels kernels_generic();
#if defined(MORPHIK_ONESTEP_HAS_avx2)
Kernels kernels_avx2();
#endif
#if defined(MORPHIK_ONESTEP_HAS_avx512)
Kernels kernels_avx512();
#endif

}  // namespace onestep_detail

class OneStepForward {
 public:
  // isa: "auto" (the fastest this CPU runs), "generic", "avx2" or "avx512". Throws std::invalid_argument when
  // the arrays' sizes disagree with `w.size` or the instruction set is not available here.
  // int8: every batch reads int8 weights with per-column scales (AVX2 and AVX-512 kernels; the generic ones keep
  // float32): faster, the outputs within the rounding; false: exact. On AVX2 one row's inputs are rounded to 16
  // bits (vpmaddwd) and more rows stay float32, six rows per pass through the weights, so a target's seeds do not
  // depend on the batch beside it (since 0.15; before, more than 8 rows read float32). The AVX-512 kernels (which
  // require VNNI) round each input row to 8-bit integers on a scale of its own and sum the products exactly in
  // 32-bit integers (vpdpbusd); a matrix whose inputs are not a multiple of 4 or outputs of 16 takes the AVX2
  // kernels' rule.
  explicit OneStepForward(OneStepWeights w, const std::string& isa = "auto", bool int8 = false);
  OneStepForward(const OneStepForward&) = delete;
  OneStepForward& operator=(const OneStepForward&) = delete;

  const OneStepSizes& size() const { return w_.size; }
  const char* isa() const { return k_.isa; }
  // Whether small batches read the weights as halves (every encoder and head matrix exactly a half, F16C kernels).
  bool reads_halves() const { return v_.ada_h != nullptr && v_.ada_q == nullptr; }
  // Whether the pass reads int8 weights (built with int8, on the AVX2 or AVX-512 kernels).
  bool reads_int8() const { return v_.ada_q != nullptr; }

  // AdaLN modulation ada (B, n_mod) of canonical targets Tc (B, row-major 4x4).
  void modulation(const double* Tc, long B, float* ada, int threads = 0) const;

  // Normalised joint values out (B, S, n_max), unclamped, for targets Tc (B, 4x4) and noise z (B, S, n_max).
  // Large batches are split over `threads` threads (0: num_threads()).
  void forward(const double* Tc, const float* z, long B, long S, float* out, int threads = 0) const;

  // The instruction sets compiled in that this CPU runs, best last ("generic" first).
  static std::vector<std::string> available_isas();

 private:
  OneStepWeights w_;
  std::vector<std::uint16_t> half_;  // the View's half copies, one after another
  std::vector<std::int8_t> q8_;      // the View's int8 copies, one after another
  std::vector<float> q8_scale_;      // and their per-column scales
  onestep_detail::View v_;
  onestep_detail::Kernels k_;
};

}  // namespace morphik
