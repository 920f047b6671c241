// morphik::Solver without Pinocchio: built from an ImportedChain (morphik/chain.hpp). <morphik/solver.hpp> adds the
// header-only Pinocchio import and the pinocchio::SE3 overloads; the compiled library includes only this header,
// so it never links Pinocchio.
//
// A solve runs the stages of the Python `morphik.Solver`, in C++: the target mapped into the canonical frame, the
// q_init shortcut, `samples` seeds from the prior (its noise drawn here) or uniform within the limits, the fused
// candidate pipeline (polish, refine, uniform restarts, select, final polish), and the map back to Pinocchio's q.
//
// Threads: one Solver per thread is safe (a Solver keeps its scratch buffers and its random stream, so its calls
// are not const); `SolverOptions::threads = 1` (the default) starts no thread. After construction,
// `solve(target, q_init, result)` allocates nothing on the heap.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "morphik/chain.hpp"
#include "morphik/errors.hpp"
#include "morphik/pipeline.hpp"

namespace morphik {

struct OneStepModel;

// Where a solve's `samples` seeds come from: the shipped (or given) prior, or uniform within the limits (the
// baseline).
enum class SeedSource { Model, Uniform };

// Seeds per solve when SolverOptions::samples is 0: a measured table chose them for each seed source on its own
// (results/seed_budget.md, 0.12: with the active set in every step, 2 model seeds and 12 uniform ones are each
// source's fastest at one target and at 512); the Python defaults (`MODEL_SAMPLES`, `UNIFORM_SAMPLES`) are read
// from here.
constexpr int kModelSamples = 2;
constexpr int kUniformSamples = 12;

// Tolerances and knobs of a Solver; the fields of the Python SolverOptions, plus the arguments of the Python
// solve() and sample() that a C++ caller sets once. Lengths are in the robot's unit (metres). The pipeline's
// defaults are PipelineOptions' (one source); Python's SolverOptions reads all of these (morphik/_defaults.py).
struct SolverOptions {
  // a solution converges within this position error [m] and this orientation error [rad] (1 degree)
  double position_tolerance = PipelineOptions{}.pos_spec;
  double orientation_tolerance = PipelineOptions{}.rot_spec;
  double position_weight = 1.0;  // weights of the two error parts in the DLS step, the test and the score; 0
  double orientation_weight = 1.0;  // drops a part (orientation_weight = 0: a position-only target)
  double damping = PipelineOptions{}.dls.damping;  // DLS damping, in units of the robot's reach
  // more DLS steps on the best `refine_candidates` seeds of a target none reached
  int refine_steps = PipelineOptions{}.refine_steps;
  int refine_candidates = PipelineOptions{}.refine_candidates;
  // uniform restarts per round for targets still failing, `restart_steps` each, up to `restart_rounds` rounds
  int restarts = PipelineOptions{}.restarts;
  int restart_steps = PipelineOptions{}.restart_steps;
  int restart_rounds = PipelineOptions{}.restart_rounds;
  // DLS steps on the selected solution, towards machine precision; in-spec candidates given that final polish in
  // turn where one stops short (a best effort far from spec, over 10 tolerances, takes at most 5)
  int final_steps = PipelineOptions{}.final_steps;
  int final_candidates = PipelineOptions{}.final_candidates;
  // restarts per batch: failing targets in chunks of max(restart_targets, ceil(restart_share * B)), the next chunk
  // only while restart_yield of the last one got solved (a single target always gets them)
  int restart_targets = PipelineOptions{}.restart_targets;
  double restart_share = PipelineOptions{}.restart_share;
  double restart_yield = PipelineOptions{}.restart_yield;
  bool early_stop = true;        // each sample stops iterating once it is within the tolerances
  bool active_set = true;        // every DLS step freezes a joint at its limit that the step pushes outwards
                                 // (DLSOptions::active_set): a seed clamped at a limit keeps converging on the
                                 // other joints instead of stalling there and sending its target to the rescue
  bool lazy_polish = true;       // solve(): seeds polished best first, the first in spec that polishes exactly
                                 // returned (the rest unpolished); false: every seed polished, the most accurate
  double noise_scale = 1.25;     // the prior's temperature in solve(): noise = noise_scale * N(0, I)
  double sample_noise_scale = 4.0;  // ... in sample() (NaN: noise_scale)
  bool sample_symmetries = true;    // sample() maps samples through the chain's wrist flips (and whole turns)
  // the Python solve() / sample() arguments
  int samples = 0;  // seeds per solve (0: kModelSamples with model seeds, kUniformSamples with uniform ones)
  int polish_steps = PipelineOptions{}.polish_steps;  // DLS steps per seed polished (0: the best raw seed, no DLS)
  int sample_polish_steps = 12;  // DLS steps on every sample()
  SeedSource seeds = SeedSource::Model;
  std::optional<std::uint64_t> seed;  // every call starts from this seed; none: one fresh stream per Solver
  std::string weights;           // a weights file (.safetensors, e.g. from Python's Solver.finetune(save=...));
                                 // "": the shipped prior beside the installed library
  int threads = 1;               // threads of sample() and batch calls (1: none started; 0: morphik's default)
  std::string isa = "auto";      // the forward pass's instruction set: auto, generic, avx2, avx512
  bool int8 = true;              // the forward pass reads int8 weights (per-column scales; AVX2 and AVX-512):
                                 // the seeds move by the rounding only; false: the weights as stored
};

// One solution.
struct IKResult {
  Eigen::VectorXd q;             // (model.nq) Pinocchio's layout; joints off the chain from q_init or q_ref
  Eigen::VectorXd joint_angles;  // (n) the chain's joint angles [rad] in the robot's convention
  double position_error = std::numeric_limits<double>::infinity();     // [m]
  double orientation_error = std::numeric_limits<double>::infinity();  // [rad]
  bool converged = false;        // within the tolerances
};

// B targets at once, the form the Python bindings call: every input the Python Solver decides per call (its
// noise draw or seeds, q_init, closest_to, the restart stream) comes in, so a Python solve reproduces exactly.
struct BatchRequest {
  long B = 0;
  const double* targets = nullptr;     // (B, 4, 4) row-major, base frame; checked (InvalidTarget)
  int S = 0;                           // seeds per target (0 with neither noise nor seeds: the q_init
                                       // shortcut alone; BatchResult::S is -1 when it does not answer)
  const float* noise = nullptr;        // (B, S, n_max) the prior's noise, temperature applied; or
  const double* seeds = nullptr;       // (B, S, n) canonical seeds (uniform or the caller's)
  const double* q_init = nullptr;      // (q_init_rows, nq), q_init_rows 1 or B; nullptr: none
  long q_init_rows = 0;
  const double* closest_to = nullptr;  // (closest_rows, nq): pick the converged candidate nearest it
  long closest_rows = 0;
  int polish_steps = PipelineOptions{}.polish_steps;
  std::uint64_t stream = 0;            // restart draws (target b: stream ^ 0xD1B54A32D192ED03 (b + 1))
  bool draw = false;                   // neither noise nor seeds: the S seeds of every target are drawn here, from
                                       // the seed source (the prior's noise at noise_scale, or uniform within the
                                       // limits), target b from the stream stream ^ 0x5851F42D4C957F2D (b + 1)
  // A veto beyond the tolerances (e.g. self-collision, which the caller checks with its own geometry):
  // admissible(admissible_context, q) with q (nq) in the model's layout; false: that configuration does not
  // count as converged, in every stage (the q_init shortcut, rescue, selection, final polish). Asked only of
  // in-spec configurations, possibly from several threads at once. nullptr: no veto.
  bool (*admissible)(void* context, const double* q) = nullptr;
  void* admissible_context = nullptr;
};

struct BatchResult {
  bool shortcut = false;  // q_init answered every target: no candidates
  int S = 0;              // candidates per target (seeds, then q_init, then closest_to); -1: seeds needed
  std::vector<double> q, angles, position_error, orientation_error;  // (B, nq), (B, n), (B), (B)
  std::vector<unsigned char> converged;                              // (B)
  std::vector<double> theta, cand_position_error, cand_orientation_error;  // (B, S, n) canonical, (B, S), (B, S)
  std::vector<unsigned char> cand_converged;                         // (B, S)
};

namespace detail {
template <class M> struct PinocchioImport;  // defined in morphik/pinocchio.hpp
template <class M, class = void> struct is_model : std::false_type {};
template <class M>
struct is_model<M, std::void_t<decltype(std::declval<const M&>().frames), decltype(std::declval<const M&>().nq)>>
    : std::true_type {};
template <class T, class = void> struct is_se3 : std::false_type {};
template <class T>
struct is_se3<T, std::void_t<decltype(std::declval<const T&>().toHomogeneousMatrix())>> : std::true_type {};
template <class T> Eigen::Matrix4d matrix_of(const T& se3) { return se3.toHomogeneousMatrix(); }
}  // namespace detail

class Solver {
 public:
  // The chain (checked: 6 to 9 joints, finite geometry, lower <= upper) with the options' weights.
  explicit Solver(ImportedChain chain, SolverOptions options = {});
  // ... with weights already read (parse_weights / load_weights).
  Solver(ImportedChain chain, SolverOptions options, const OneStepModel& weights);
  // The chain base -> tip of a Pinocchio model (base "": the model's root); morphik/solver.hpp defines it.
  template <class Model, std::enable_if_t<detail::is_model<Model>::value, int> = 0>
  Solver(const Model& model, const std::string& tip, const std::string& base = "", SolverOptions options = {})
      : Solver(detail::PinocchioImport<Model>::import(model, tip, base), std::move(options)) {}

  Solver(Solver&&) noexcept;
  Solver& operator=(Solver&&) noexcept;
  Solver(const Solver&) = delete;
  Solver& operator=(const Solver&) = delete;
  ~Solver();

  // One target (row-major 4x4 or a pinocchio::SE3 in the base frame), model seeds; InvalidTarget for a target that
  // is not a finite rigid transform. Unreachable targets come back with converged = false and the best effort.
  IKResult solve(const Eigen::Matrix4d& target);
  // Tracking: q_init (model.nq; wrong size: InvalidArgument) is returned unchanged where it solves the target,
  // polished where polish_steps bring it in spec, and joins the candidates otherwise. Outside the limits it is
  // clamped first.
  IKResult solve(const Eigen::Matrix4d& target, const Eigen::VectorXd& q_init);
  // The same into `result`, reusing its storage: after construction this allocates nothing on the heap.
  void solve(const Eigen::Matrix4d& target, const Eigen::VectorXd& q_init, IKResult& result);
  void solve(const Eigen::Matrix4d& target, IKResult& result);
  // n polished samples (the Python sample() rules: seeds at sample_noise_scale, sample_polish_steps DLS steps,
  // no refinement or restarts, then the flips of the chain's spherical wrists and shoulders at random; `turns`
  // also spreads joints with more than a turn of range over their whole turns, as Python's sample(turns=True));
  // every sample, converged or not.
  std::vector<IKResult> sample(const Eigen::Matrix4d& target, int n, bool turns = false);

  template <class SE3, std::enable_if_t<detail::is_se3<SE3>::value, int> = 0>
  IKResult solve(const SE3& target) { return solve(detail::matrix_of(target)); }
  template <class SE3, std::enable_if_t<detail::is_se3<SE3>::value, int> = 0>
  IKResult solve(const SE3& target, const Eigen::VectorXd& q_init) { return solve(detail::matrix_of(target), q_init); }
  template <class SE3, std::enable_if_t<detail::is_se3<SE3>::value, int> = 0>
  void solve(const SE3& target, const Eigen::VectorXd& q_init, IKResult& result) {
    solve(detail::matrix_of(target), q_init, result);
  }
  template <class SE3, std::enable_if_t<detail::is_se3<SE3>::value, int> = 0>
  std::vector<IKResult> sample(const SE3& target, int n, bool turns = false) {
    return sample(detail::matrix_of(target), n, turns);
  }

  // B targets with every random input given (the Python bindings' call); result buffers are resized.
  void solve_batch(const BatchRequest& request, BatchResult& result);
  // Canonical seeds (B, S, n) of the prior for canonical targets Tc (B, 4, 4) and noise z (B, S, n_max).
  void model_seeds(const double* Tc, const float* z, long B, long S, double* theta);
  // Targets (B, 4, 4) in the base frame -> the canonical frame (unit reach); checked (InvalidTarget).
  void to_canonical(const double* T, long B, double* Tc) const;

  const ImportedChain& chain() const;       // the chain as given (axes normalised)
  const Chain& canonical() const;           // the canonical chain the stages run on
  const SolverOptions& options() const;
  int n() const;                            // chain joints
  int nq() const;                           // the model's configuration size
  int n_max() const;                        // the network's joint slots (0 without a network)
  double scale() const;                     // canonical length = scale * the robot's length
  const double* base() const;               // (4, 4): T_robot = base * unscale(T_canonical)
  const double* flips() const;              // (n): q = flips * theta + offsets
  const double* offsets() const;
  bool has_network() const;
  const char* isa() const;                  // the forward pass's instruction set ("" without a network)

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace morphik
