// morphik::Solver: the stages of a solve after the chain import, in the order of python/morphik/solver.py.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "morphik/canonical.hpp"
#include "morphik/chain_solver.hpp"
#include "morphik/dls.hpp"
#include "morphik/kinematics.hpp"
#include "morphik/onestep.hpp"
#include "morphik/parallel.hpp"
#include "morphik/pipeline.hpp"
#include "morphik/random.hpp"
#include "morphik/symmetry.hpp"
#include "morphik/weights.hpp"
#include "scratch.hpp"

namespace morphik {

namespace {

constexpr double kRotationTolerance = 1e-6;  // python/morphik/poses.py: ROTATION_TOLERANCE
constexpr double kBottomRowTolerance = 1e-9;  // ... BOTTOM_ROW_TOLERANCE

std::string joint_list(const ImportedChain& c) {
  std::string out;
  for (const auto& s : c.map.joint_names) out += (out.empty() ? "" : ", ") + s;
  return out;
}

// The checks of the Python Chain and import_chain, and the axes normalised as the Python Chain does.
void check_chain(ImportedChain& ic) {
  Chain& c = ic.chain;
  const std::string& name = ic.name;
  if (c.n <= 0) throw InvalidChain("chain '" + name + "' has no joints");
  const size_t n = (size_t)c.n;
  if (c.w.size() != 3 * n || c.p.size() != 3 * n || c.lower.size() != n || c.upper.size() != n)
    throw InvalidArgument("chain '" + name + "': w, p must hold 3n and lower, upper n entries for n = " +
                          std::to_string(n));
  auto finite = [](const std::vector<double>& v) {
    return std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
  };
  for (auto [v, key] : {std::make_pair(&c.w, "w"), std::make_pair(&c.p, "p"), std::make_pair(&c.lower, "lower"),
                        std::make_pair(&c.upper, "upper")})
    if (!finite(*v)) throw InvalidChain("chain '" + name + "': " + key + " contains NaN or inf");
  if (!std::all_of(c.M.begin(), c.M.end(), [](double x) { return std::isfinite(x); }))
    throw InvalidChain("chain '" + name + "': M contains NaN or inf");
  for (size_t i = 0; i < n; ++i) {
    double* w = c.w.data() + 3 * i;
    const double norm = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    if (norm < 1e-12) throw InvalidChain("chain '" + name + "': zero axis direction at joint " + std::to_string(i));
    if (std::abs(norm - 1.0) > 4e-16)  // a unit axis (as the Python Chain hands it over) is kept bit for bit
      for (int k = 0; k < 3; ++k) w[k] /= norm;
    if (c.lower[i] > c.upper[i]) {
      const std::string joint = i < ic.map.joint_names.size() ? "'" + ic.map.joint_names[i] + "'" : std::to_string(i);
      throw InvalidChain("chain '" + name + "': lower limit above upper limit at joint " + joint + " (lower " +
                         std::to_string(c.lower[i]) + ", upper " + std::to_string(c.upper[i]) + ")");
    }
  }
  if (c.n < kMinDof || c.n > kMaxDof)
    throw InvalidChain("the chain " + (ic.base.empty() ? std::string("universe") : ic.base) + " -> " + ic.tip +
                       " has " + std::to_string(c.n) + " joints (" + joint_list(ic) + "); morphik's model handles " +
                       std::to_string(kMinDof) + " to " + std::to_string(kMaxDof) + ". Pick a base or tip that gives " +
                       std::to_string(kMinDof) + "-" + std::to_string(kMaxDof) + " joints");
  const JointMap& m = ic.map;
  if (m.nq < 1 || m.idx_q.size() != n || m.continuous.size() != n || m.q_ref.size() != m.nq)
    throw InvalidArgument("chain '" + name + "': the joint map needs idx_q and continuous of n entries and q_ref of nq");
  for (size_t i = 0; i < n; ++i)
    if (m.idx_q[i] < 0 || m.idx_q[i] + (m.continuous[i] ? 1 : 0) >= m.nq)
      throw InvalidArgument("chain '" + name + "': idx_q entry " + std::to_string(i) + " outside q");
  if (!m.q_ref.allFinite()) throw InvalidArgument("q_ref contains NaN or inf");
}

void check_options(const SolverOptions& o) {
  auto bad = [](const std::string& what) { throw InvalidArgument("SolverOptions: " + what); };
  if (!(o.position_weight >= 0) || !(o.orientation_weight >= 0) || !(o.position_weight + o.orientation_weight > 0) ||
      !std::isfinite(o.position_weight) || !std::isfinite(o.orientation_weight))
    bad("weights must be >= 0 and not both 0");
  if (!(o.position_tolerance > 0) || !(o.orientation_tolerance > 0) || !std::isfinite(o.position_tolerance) ||
      !std::isfinite(o.orientation_tolerance))
    bad("position_tolerance and orientation_tolerance must be positive numbers");
  if (!(o.damping >= 0) || !std::isfinite(o.damping)) bad("damping must be a number >= 0");
  if (o.refine_steps < 0 || o.refine_candidates < 0 || o.restarts < 0 || o.restart_steps < 0 || o.restart_rounds < 0 ||
      o.final_steps < 0 || o.polish_steps < 0 || o.sample_polish_steps < 0)
    bad("step counts must be >= 0");
  if (o.samples < 0) bad("samples must be >= 1 (0: by seed source), got " + std::to_string(o.samples));
  if (o.final_candidates < 0 || o.restart_targets < 0) bad("final_candidates and restart_targets must be >= 0");
  if (!(o.restart_share >= 0 && o.restart_share <= 1) || !(o.restart_yield >= 0 && o.restart_yield <= 1))
    bad("restart_share and restart_yield must be in [0, 1]");
  if (!(o.noise_scale >= 0) || !std::isfinite(o.noise_scale)) bad("noise_scale must be a number >= 0");
  if (!std::isnan(o.sample_noise_scale) && !(o.sample_noise_scale >= 0 && std::isfinite(o.sample_noise_scale)))
    bad("sample_noise_scale must be a number >= 0 (NaN: noise_scale)");
  if (o.threads < 0) bad("threads must be >= 0");
}

// The checks of python/morphik/poses.py, as_poses: NaN/inf first, then the bottom row, then the rotation block,
// each naming every offending target (the first 10).
void require_poses(const double* T, long B) {
  for (PoseDefect defect : {kPoseNotFinite, kPoseBottomRow, kPoseNotRotation}) {
    std::string idx;
    long count = 0;
    for (long b = 0; b < B; ++b)
      if (pose_defect(T + 16 * b, kRotationTolerance, kBottomRowTolerance) == defect) {
        if (count < 10) idx += (idx.empty() ? "" : ", ") + std::to_string(b);
        ++count;
      }
    if (count == 0) continue;
    const std::string which = "targets [" + idx + "]" + (count > 10 ? " (and " + std::to_string(count - 10) + " more)" : "");
    if (defect == kPoseNotFinite) throw InvalidTarget(which + " contain NaN or inf");
    if (defect == kPoseBottomRow)
      throw InvalidTarget(which + " have a bottom row other than [0, 0, 0, 1]; a pose is a rigid transform");
    throw InvalidTarget(which + " have a 3x3 block that is not a rotation (R R^T != I or det R != 1)");
  }
}

}  // namespace

// Scratch tags of this file (scratch.hpp), apart from pipeline.cpp's (0 to 99), whose buffers are alive while
// the veto runs.
enum : int { kVetoAngles = 100, kVetoQ };

struct Solver::Impl {
  ImportedChain src;
  SolverOptions opt;
  Chain canon;
  double base[16], base_inv[16], scale = 1.0;
  std::vector<double> flips, offsets;
  PipelineOptions popt;
  DLSOptions polish_opt;  // the Polisher's: early stop at the tolerances
  std::unique_ptr<OneStepForward> net;
  std::vector<double> net_lower, net_upper;  // the network's view of the canonical limits (network_view)
  std::vector<int> turn_cols;
  std::vector<Flip> triples;
  std::uint64_t stream = 0;
  int n = 0, nq = 0, n_max = 0;

  // workspace of the single-target calls (sized at construction: they allocate nothing)
  struct Work {
    std::vector<double> Tc, th0, ep0, eo0, ref, theta, ep, eo, sel, pe, re, q_row, ang_row;
    std::vector<float> z, x, drawn_z;
    std::vector<double> drawn_seeds;
    std::vector<unsigned char> ok0, untouched, inlim;
    std::unique_ptr<bool[]> okc;
    size_t okc_size = 0;
    std::vector<Pose> poses;
    std::vector<Selected> picks;
  } work;
  BatchResult one;  // the single-target calls' result buffers

  double pos_tol_user() const { return opt.position_tolerance; }
  bool in_spec_user(double ep, double eo) const {  // Polisher.in_spec: errors in the robot's units
    return (!(opt.position_weight > 0) || ep < opt.position_tolerance) &&
           (!(opt.orientation_weight > 0) || eo < opt.orientation_tolerance);
  }
  double score_user(double ep, double eo) const {  // Polisher.score
    double s = 0.0;
    if (opt.position_weight > 0) s = s + ep / opt.position_tolerance;
    if (opt.orientation_weight > 0) s = s + eo / opt.orientation_tolerance;
    return s;
  }
  // DLS `steps` steps on theta (n, in place) towards canonical Tc; errors in the robot's units.
  void polish(double* theta, const double* Tc, int steps, bool early, double& ep, double& eo, std::vector<double>& pe,
              std::vector<double>& re) const {
    DLSOptions o = early ? polish_opt : popt.dls;
    if (!early) o.pos_tol = o.rot_tol = 0.0;
    o.steps = steps;
    pe.resize(steps + 1);
    re.resize(steps + 1);
    dls(canon.view(), canon.lower.data(), canon.upper.data(), theta, pose_from(Tc), o, pe.data(), re.data());
    ep = pe[steps] / scale;
    eo = re[steps];
  }
  void to_user(const double* theta, double* angles, double* q) const {
    for (int i = 0; i < n; ++i)
      angles[i] = std::min(std::max(theta[i] * flips[i] + offsets[i], src.chain.lower[i]), src.chain.upper[i]);
    src.map.to_q(angles, q);
  }
  // The request's veto, asked of canonical angles (PipelineOptions::admissible's context: the request).
  struct Veto {
    const Impl* impl;
    const BatchRequest* request;
    bool operator()(const double* theta) const {
      if (request->admissible == nullptr) return true;
      Scratch<double, kVetoAngles> angles(impl->n);
      Scratch<double, kVetoQ> q(impl->nq);
      impl->to_user(theta, angles.data(), q.data());
      return request->admissible(request->admissible_context, q.data());
    }
    static bool call(void* context, const double* theta) { return (*static_cast<const Veto*>(context))(theta); }
  };
  void from_user(const double* q, double* theta) const {  // (angles - offsets) * flips
    src.map.from_q(q, theta);
    for (int i = 0; i < n; ++i) theta[i] = (theta[i] - offsets[i]) * flips[i];
  }
  void to_canonical(const double* T, double* Tc) const {
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) {
        double s = 0.0;
        for (int k = 0; k < 4; ++k) s += base_inv[4 * r + k] * T[4 * k + c];
        Tc[4 * r + c] = s;
      }
    for (int r = 0; r < 3; ++r) Tc[4 * r + 3] *= scale;
  }
  int threads() const { return opt.threads == 0 ? num_threads() : opt.threads; }

  // Box-Muller normals scaled by `temperature` into z (S, n_max), the first n slots of each row (the rest 0).
  void draw_noise(std::uint64_t& s, long S, double temperature, float* z) const {
    const float t = (float)temperature;
    for (long r = 0; r < S; ++r) {
      float* row = z + r * n_max;
      for (int j = n; j < n_max; ++j) row[j] = 0.0f;
      for (int j = 0; j < n; j += 2) {
        const double u1 = (double)((splitmix(s) >> 11) + 1) * 0x1.0p-53;  // (0, 1]
        const double u2 = uniform01(s);
        const double rad = std::sqrt(-2.0 * std::log(u1));
        row[j] = (float)(rad * std::cos(kTwoPi * u2)) * t;
        if (j + 1 < n) row[j + 1] = (float)(rad * std::sin(kTwoPi * u2)) * t;
      }
    }
  }
  void draw_uniform(std::uint64_t& s, long S, double* theta) const {
    for (long r = 0; r < S; ++r)
      for (int i = 0; i < n; ++i)
        theta[r * n + i] = canon.lower[i] + (canon.upper[i] - canon.lower[i]) * uniform01(s);
  }
  // The seed draws of target b of a batch (BatchRequest::draw): its own stream, apart from the restarts'.
  static std::uint64_t draw_stream(std::uint64_t stream, long b) {
    return stream ^ (std::uint64_t)(0x5851F42D4C957F2DULL * (std::uint64_t)(b + 1));
  }
  std::uint64_t call_stream() {  // the generator of one call: the seed, else the solver's own stream
    if (opt.seed) return *opt.seed;
    const std::uint64_t s = stream;
    stream = splitmix(stream);
    return s;
  }
  void model_seeds(const double* Tc, const float* z, long B, long S, double* theta, float* x) const {
    net->forward(Tc, z, B, S, x, threads());
    const double *lo = net_lower.data(), *hi = net_upper.data();  // network_view's limits, within the chain's
    for (long r = 0; r < B * S; ++r)
      for (int j = 0; j < n; ++j) {  // mid + half * x, clamped: the limits map [-1, 1]
        const double v = 0.5 * (lo[j] + hi[j]) + 0.5 * (hi[j] - lo[j]) * (double)x[r * n_max + j];
        theta[r * n + j] = std::max(lo[j], std::min(hi[j], v));
      }
  }
  void run(const BatchRequest& r, BatchResult& out, Work& w);
  void single(const Eigen::Matrix4d& target, const Eigen::VectorXd* q_init, IKResult& result);
};

Solver::Solver(ImportedChain chain, SolverOptions options) : impl_(new Impl) {
  check_options(options);
  if (options.seeds == SeedSource::Model) {
    const OneStepModel model = load_weights(options.weights.empty() ? default_weights_path() : options.weights);
    *this = Solver(std::move(chain), std::move(options), model);
  } else {
    *this = Solver(std::move(chain), std::move(options), OneStepModel{});
  }
}

Solver::Solver(ImportedChain chain, SolverOptions options, const OneStepModel& weights) : impl_(new Impl) {
  check_options(options);
  Impl& m = *impl_;
  check_chain(chain);
  m.src = std::move(chain);
  m.opt = std::move(options);
  if (m.opt.samples == 0) m.opt.samples = m.opt.seeds == SeedSource::Model ? kModelSamples : kUniformSamples;
  m.n = m.src.chain.n;
  m.nq = m.src.map.nq;
  const int n = m.n;
  CanonicalResult cr;
  try {
    cr = canonicalize(m.src.chain.view(), m.src.chain.lower.data(), m.src.chain.upper.data());
  } catch (const std::invalid_argument& e) {
    throw InvalidChain("chain '" + m.src.name + "': " + e.what());
  }
  m.canon.n = n;
  m.canon.w = cr.w;
  for (int i = 0; i < n; ++i) {  // the Python CanonicalChain's Chain normalises its axes once more
    double* w = m.canon.w.data() + 3 * i;
    const double norm = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    for (int k = 0; k < 3; ++k) w[k] /= norm;
  }
  m.canon.p = cr.p;
  m.canon.lower = cr.lower;
  m.canon.upper = cr.upper;
  std::copy(cr.M, cr.M + 16, m.canon.M.begin());
  std::copy(cr.base, cr.base + 16, m.base);
  m.flips = cr.flips;
  m.offsets = cr.offsets;
  m.scale = cr.scale;
  for (int i = 0; i < 16; ++i) m.base_inv[i] = 0.0;  // rigid inverse [R^T, -R^T t]
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m.base_inv[4 * r + c] = m.base[4 * c + r];
    m.base_inv[4 * r + 3] = -(m.base[r] * m.base[3] + m.base[4 + r] * m.base[7] + m.base[8 + r] * m.base[11]);
  }
  m.base_inv[15] = 1.0;

  const SolverOptions& o = m.opt;
  PipelineOptions& p = m.popt;
  p.pos_spec = o.position_tolerance * m.scale;
  p.rot_spec = o.orientation_tolerance;
  p.dls.damping = o.damping;
  p.dls.pos_weight = o.position_weight;
  p.dls.rot_weight = o.orientation_weight;
  p.dls.adaptive = true;
  p.dls.active_set = o.active_set;
  p.dls.pos_tol = o.early_stop ? p.pos_spec : 0.0;
  p.dls.rot_tol = o.early_stop ? p.rot_spec : 0.0;
  p.polish_steps = o.polish_steps;
  p.lazy = o.lazy_polish;
  p.refine_steps = o.refine_steps;
  p.refine_candidates = o.refine_candidates;
  p.restarts = o.restarts;
  p.restart_rounds = o.restart_rounds;
  p.restart_steps = o.restart_steps;
  p.final_steps = o.final_steps;
  p.final_candidates = o.final_candidates;
  p.restart_targets = o.restart_targets;
  p.restart_share = o.restart_share;
  p.restart_yield = o.restart_yield;
  m.polish_opt = p.dls;
  if (o.early_stop) {
    m.polish_opt.pos_tol = o.position_weight > 0 ? p.pos_spec : INFINITY;
    m.polish_opt.rot_tol = o.orientation_weight > 0 ? p.rot_spec : INFINITY;
  }

  if (o.seeds == SeedSource::Model) {
    if (weights.config.n_max < n)
      throw CheckpointError("the network of '" + weights.source + "' has " + std::to_string(weights.config.n_max) +
                                " joint slots; chain '" + m.src.name + "' has " + std::to_string(n) + " joints",
                            weights.source);
    try {
      const Chain view = network_view(m.canon);  // ranges of more than a turn, as the network was trained
      m.net = std::make_unique<OneStepForward>(encode_robot(weights, view), o.isa, o.int8);
      m.net_lower = view.lower;
      m.net_upper = view.upper;
    } catch (const std::invalid_argument& e) {
      throw InvalidArgument(e.what());
    }
    m.n_max = m.net->size().n_max;
  }
  for (int i = 0; i < n; ++i)  // symmetry.turn_joints, continuous joints skipped
    if (!m.src.map.continuous[i] && std::isfinite(m.canon.lower[i]) && std::isfinite(m.canon.upper[i]) &&
        m.canon.upper[i] - m.canon.lower[i] > kTwoPi + 1e-6)
      m.turn_cols.push_back(i);
  m.triples = flip_triples(m.canon);
  if (!o.seed) {
    std::random_device rd;
    m.stream = ((std::uint64_t)rd() << 32) ^ rd();
  }

  // the single-target calls' buffers, at their largest
  Impl::Work& w = m.work;
  const int S = o.samples + 2, steps = std::max({o.polish_steps, o.refine_steps, o.restart_steps, o.final_steps, 1});
  w.Tc.resize(16);
  w.th0.resize(n);
  w.ep0.resize(1);
  w.eo0.resize(1);
  w.ok0.resize(1);
  w.untouched.resize(1);
  w.inlim.resize(1);
  w.ref.resize(n);
  w.theta.reserve((size_t)S * n);
  w.ep.reserve(S);
  w.eo.reserve(S);
  w.sel.resize(n);
  w.pe.reserve(steps + 1);
  w.re.reserve(steps + 1);
  w.z.reserve((size_t)S * std::max(1, m.n_max));
  w.x.reserve((size_t)S * std::max(1, m.n_max));
  w.okc.reset(new bool[S]);
  w.okc_size = S;
  w.poses.reserve(1);
  w.picks.reserve(1);
  w.q_row.resize(m.nq);
  w.ang_row.resize(n);
  BatchResult& one = m.one;
  one.q.reserve(m.nq);
  one.angles.reserve(n);
  one.position_error.reserve(1);
  one.orientation_error.reserve(1);
  one.converged.reserve(1);
  one.theta.reserve((size_t)S * n);
  one.cand_position_error.reserve(S);
  one.cand_orientation_error.reserve(S);
  one.cand_converged.reserve(S);
}

Solver::Solver(Solver&&) noexcept = default;
Solver& Solver::operator=(Solver&&) noexcept = default;
Solver::~Solver() = default;

void Solver::Impl::run(const BatchRequest& r, BatchResult& out, Work& w) {
  const long B = r.B;
  if (B < 1) throw InvalidTarget("targets is an empty batch; give at least one pose");
  const bool probe = r.q_init && !r.noise && !r.seeds && !r.draw && r.S == 0;  // the q_init shortcut alone
  if (r.S < 1 && !probe) throw InvalidArgument("samples must be an integer >= 1, got " + std::to_string(r.S));
  if (r.polish_steps < 0) throw InvalidArgument("polish_steps must be an integer >= 0");
  if (r.draw && (r.noise || r.seeds)) throw InvalidArgument("give noise, seeds, or draw, not two of them");
  if ((r.noise == nullptr) == (r.seeds == nullptr) && !probe && !r.draw)
    throw InvalidArgument("give either noise or seeds");
  if (r.noise != nullptr && !net) throw InvalidArgument("noise given to a solver without a network");
  if (r.q_init && r.q_init_rows != 1 && r.q_init_rows != B)
    throw InvalidArgument(std::to_string(r.q_init_rows) + " configurations for " + std::to_string(B) + " targets");
  if (r.closest_to && r.closest_rows != 1 && r.closest_rows != B)
    throw InvalidArgument(std::to_string(r.closest_rows) + " configurations for " + std::to_string(B) + " targets");
  require_poses(r.targets, B);
  auto finite_rows = [&](const double* q, long rows, const char* what) {
    for (long i = 0; i < rows * nq; ++i)
      if (!std::isfinite(q[i])) throw InvalidArgument(std::string(what) + " contains NaN or inf");
  };
  if (r.q_init) finite_rows(r.q_init, r.q_init_rows, "q_init");
  if (r.closest_to) finite_rows(r.closest_to, r.closest_rows, "closest_to");
  w.Tc.resize(16 * B);
  for (long b = 0; b < B; ++b) to_canonical(r.targets + 16 * b, w.Tc.data() + 16 * b);
  const double* Tc = w.Tc.data();
  Veto veto{this, &r};
  out.shortcut = false;
  out.q.resize(B * nq);
  out.angles.resize(B * n);
  out.position_error.resize(B);
  out.orientation_error.resize(B);
  out.converged.resize(B);

  // q_init: returned as it is where it solves the target, polished where it nearly does, else a candidate
  if (r.q_init) {
    w.th0.resize(B * n);
    w.ep0.resize(B);
    w.eo0.resize(B);
    w.ok0.resize(B);
    w.untouched.resize(B);
    w.inlim.resize(B);
    bool all = true;
    for (long b = 0; b < B; ++b) {
      double* th = w.th0.data() + b * n;
      from_user(r.q_init + (r.q_init_rows == 1 ? 0 : b) * nq, th);
      bool inside = true;
      for (int i = 0; i < n; ++i) {  // outside the limits: clamped
        const double c = std::min(std::max(th[i], canon.lower[i]), canon.upper[i]);
        inside = inside && c == th[i];
        th[i] = c;
      }
      polish(th, Tc + 16 * b, 0, true, w.ep0[b], w.eo0[b], w.pe, w.re);
      w.ok0[b] = in_spec_user(w.ep0[b], w.eo0[b]) && veto(th);
      w.untouched[b] = w.ok0[b] && inside;
      all = all && w.ok0[b];
    }
    if (r.polish_steps > 0 && !all) {
      all = true;
      for (long b = 0; b < B; ++b) {
        if (!w.ok0[b]) {
          polish(w.th0.data() + b * n, Tc + 16 * b, r.polish_steps, true, w.ep0[b], w.eo0[b], w.pe, w.re);
          w.ok0[b] = in_spec_user(w.ep0[b], w.eo0[b]) && veto(w.th0.data() + b * n);
        }
        all = all && w.ok0[b];
      }
    }
    if (all) {
      out.shortcut = true;
      out.S = 0;
      for (long b = 0; b < B; ++b) {
        const double* qi = r.q_init + (r.q_init_rows == 1 ? 0 : b) * nq;
        if (w.untouched[b]) {  // in spec as given: returned bit for bit
          std::copy(qi, qi + nq, out.q.data() + b * nq);
          src.map.from_q(qi, out.angles.data() + b * n);
        } else {
          to_user(w.th0.data() + b * n, out.angles.data() + b * n, out.q.data() + b * nq);
        }
        out.position_error[b] = w.ep0[b];
        out.orientation_error[b] = w.eo0[b];
        out.converged[b] = w.ok0[b];
      }
      out.theta.clear();
      out.cand_position_error.clear();
      out.cand_orientation_error.clear();
      out.cand_converged.clear();
      return;
    }
    if (probe) {  // the shortcut does not answer: the caller draws seeds and calls again
      out.S = -1;
      return;
    }
  }
  if (r.closest_to) {
    w.ref.resize(B * n);
    for (long b = 0; b < B; ++b) from_user(r.closest_to + (r.closest_rows == 1 ? 0 : b) * nq, w.ref.data() + b * n);
  }
  const int S0 = r.S, S = S0 + (r.q_init ? 1 : 0) + (r.closest_to ? 1 : 0);
  out.S = S;
  out.theta.resize((size_t)B * S * n);
  out.cand_position_error.resize((size_t)B * S);
  out.cand_orientation_error.resize((size_t)B * S);
  out.cand_converged.resize((size_t)B * S);
  double* theta = out.theta.data();
  const float* noise = r.noise;
  const double* seeds = r.seeds;
  if (r.draw) {  // the seed source's draws, one stream per target: target b's draws whatever the batch size
    if (opt.seeds == SeedSource::Model) {
      w.drawn_z.resize((size_t)B * S0 * n_max);
      for (long b = 0; b < B; ++b) {
        std::uint64_t st = draw_stream(r.stream, b);
        draw_noise(st, S0, opt.noise_scale, w.drawn_z.data() + (size_t)b * S0 * n_max);
      }
      noise = w.drawn_z.data();
    } else {
      w.drawn_seeds.resize((size_t)B * S0 * n);
      for (long b = 0; b < B; ++b) {
        std::uint64_t st = draw_stream(r.stream, b);
        draw_uniform(st, S0, w.drawn_seeds.data() + (size_t)b * S0 * n);
      }
      seeds = w.drawn_seeds.data();
    }
  }
  if (noise) {
    w.x.resize((size_t)B * S0 * n_max);
    if (S == S0) {
      model_seeds(Tc, noise, B, S0, theta, w.x.data());
    } else {  // seeds then the extra candidates per target
      w.theta.resize((size_t)B * S0 * n);
      model_seeds(Tc, noise, B, S0, w.theta.data(), w.x.data());
      for (long b = 0; b < B; ++b)
        std::copy(w.theta.data() + b * S0 * n, w.theta.data() + (b + 1) * S0 * n, theta + b * S * n);
    }
  } else {
    for (long b = 0; b < B; ++b) std::copy(seeds + b * S0 * n, seeds + (b + 1) * S0 * n, theta + b * S * n);
  }
  for (long b = 0; b < B; ++b) {
    int s = S0;
    if (r.q_init) std::copy(w.th0.data() + b * n, w.th0.data() + (b + 1) * n, theta + (b * S + s++) * n);
    if (r.closest_to) std::copy(w.ref.data() + b * n, w.ref.data() + (b + 1) * n, theta + (b * S + s) * n);
  }

  PipelineOptions po = popt;
  po.polish_steps = r.polish_steps;
  po.select = r.closest_to == nullptr;
  if (r.admissible) po.admissible = Admissible{&Veto::call, &veto};
  double* ep = out.cand_position_error.data();
  double* eo = out.cand_orientation_error.data();
  if (w.okc_size < (size_t)B * S) {
    w.okc.reset(new bool[(size_t)B * S]);
    w.okc_size = (size_t)B * S;
  }
  bool* okc = w.okc.get();
  w.sel.resize(B * n);
  w.poses.resize(B);
  w.picks.resize(B);
  for (long b = 0; b < B; ++b) w.poses[b] = pose_from(Tc + 16 * b);
  // the fused stages of the Python path (restarts bounded per batch; target b's draws from its own stream)
  morphik::solve_batch(canon.view(), canon.lower.data(), canon.upper.data(), theta, B, S, w.poses.data(), po, r.stream, ep, eo,
              okc, w.picks.data(), w.sel.data());
  for (long i = 0; i < B * S; ++i) ep[i] /= scale;
  if (po.select)
    for (long b = 0; b < B; ++b) {
      out.position_error[b] = w.picks[b].ep / scale;
      out.orientation_error[b] = w.picks[b].eo;
      out.converged[b] = w.picks[b].ok;
    }
  for (long i = 0; i < B * S; ++i) out.cand_converged[i] = okc[i];

  if (!po.select) {  // the in-spec candidate nearest closest_to, else the most accurate; then the final polish
    for (long b = 0; b < B; ++b) {
      const double* ref = w.ref.data() + b * n;
      int pick = -1, best_acc = 0;
      double best = INFINITY, best_score = INFINITY;
      bool any = false;
      for (int s = 0; s < S; ++s) {
        const double* th = theta + (b * S + s) * n;
        const double acc = score_user(ep[b * S + s], eo[b * S + s]);
        if (acc < best_score) {
          best_score = acc;
          best_acc = s;
        }
        if (!okc[b * S + s]) continue;
        any = true;
        double d2 = 0.0;
        for (int i = 0; i < n; ++i) {
          double d = std::abs((th[i] * flips[i] + offsets[i]) - (ref[i] * flips[i] + offsets[i]));
          if (src.map.continuous[i]) {
            d = std::fmod(d, kTwoPi);
            d = std::min(d, kTwoPi - d);
          }
          d2 += d * d;
        }
        const double dist = std::sqrt(d2);
        if (pick < 0 || dist < best) {
          best = dist;
          pick = s;
        }
      }
      if (!any) pick = best_acc;
      double* sel = w.sel.data() + b * n;
      std::copy(theta + (b * S + pick) * n, theta + (b * S + pick + 1) * n, sel);
      double sep = ep[b * S + pick], seo = eo[b * S + pick];
      bool sok = okc[b * S + pick];
      if (r.polish_steps > 0 && opt.final_steps > 0) {
        w.ang_row.assign(sel, sel + n);
        double e2p, e2o;
        polish(w.ang_row.data(), Tc + 16 * b, final_polish_steps(opt.final_steps, score_user(sep, seo), sok), false,
               e2p, e2o, w.pe, w.re);
        const bool spec = in_spec_user(e2p, e2o) && veto(w.ang_row.data());
        if (score_user(e2p, e2o) < score_user(sep, seo) && (spec || !sok)) {
          std::copy(w.ang_row.begin(), w.ang_row.end(), sel);
          sep = e2p;
          seo = e2o;
          sok = spec;
        }
      }
      out.position_error[b] = sep;
      out.orientation_error[b] = seo;
      out.converged[b] = sok;
    }
  }
  for (long b = 0; b < B; ++b) to_user(w.sel.data() + b * n, out.angles.data() + b * n, out.q.data() + b * nq);
}

void Solver::Impl::single(const Eigen::Matrix4d& target, const Eigen::VectorXd* q_init, IKResult& result) {
  if (q_init && q_init->size() != nq)
    throw InvalidArgument("q_init must have model.nq = " + std::to_string(nq) + " entries, got " +
                          std::to_string(q_init->size()));
  double T[16];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T[4 * r + c] = target(r, c);
  BatchRequest req;
  req.B = 1;
  req.targets = T;
  req.S = opt.samples;
  req.polish_steps = opt.polish_steps;
  if (q_init) {
    req.q_init = q_init->data();
    req.q_init_rows = 1;
  }
  std::uint64_t s = call_stream();
  require_poses(T, 1);
  if (opt.seeds == SeedSource::Model) {
    work.z.resize((size_t)opt.samples * n_max);
    draw_noise(s, opt.samples, opt.noise_scale, work.z.data());
    req.noise = work.z.data();
  } else {
    work.theta.resize((size_t)opt.samples * n);
    draw_uniform(s, opt.samples, work.theta.data());
    req.seeds = work.theta.data();
  }
  req.stream = splitmix(s) >> 2;
  run(req, one, work);
  result.q.resize(nq);
  result.joint_angles.resize(n);
  std::copy(one.q.begin(), one.q.begin() + nq, result.q.data());
  std::copy(one.angles.begin(), one.angles.begin() + n, result.joint_angles.data());
  result.position_error = one.position_error[0];
  result.orientation_error = one.orientation_error[0];
  result.converged = one.converged[0];
}

IKResult Solver::solve(const Eigen::Matrix4d& target) {
  IKResult r;
  impl_->single(target, nullptr, r);
  return r;
}

IKResult Solver::solve(const Eigen::Matrix4d& target, const Eigen::VectorXd& q_init) {
  IKResult r;
  impl_->single(target, &q_init, r);
  return r;
}

void Solver::solve(const Eigen::Matrix4d& target, const Eigen::VectorXd& q_init, IKResult& result) {
  impl_->single(target, &q_init, result);
}

void Solver::solve(const Eigen::Matrix4d& target, IKResult& result) { impl_->single(target, nullptr, result); }

std::vector<IKResult> Solver::sample(const Eigen::Matrix4d& target, int count, bool turns) {
  Impl& m = *impl_;
  if (count < 1) throw InvalidArgument("n must be an integer >= 1, got " + std::to_string(count));
  double T[16], Tc[16];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T[4 * r + c] = target(r, c);
  require_poses(T, 1);
  m.to_canonical(T, Tc);
  const int n = m.n;
  std::uint64_t s = m.call_stream();
  std::vector<double> theta((size_t)count * n);
  if (m.opt.seeds == SeedSource::Model) {
    std::vector<float> z((size_t)count * m.n_max), x((size_t)count * m.n_max);
    std::vector<double> Tcs(16 * (size_t)count);
    const double hot = std::isnan(m.opt.sample_noise_scale) ? m.opt.noise_scale : m.opt.sample_noise_scale;
    m.draw_noise(s, count, hot, z.data());
    m.net->forward(Tc, z.data(), 1, count, x.data(), m.threads());
    const double *lo = m.canon.lower.data(), *hi = m.canon.upper.data();
    for (long r = 0; r < count; ++r)
      for (int j = 0; j < n; ++j) {
        const double v = 0.5 * (lo[j] + hi[j]) + 0.5 * (hi[j] - lo[j]) * (double)x[r * m.n_max + j];
        theta[r * n + j] = std::max(lo[j], std::min(hi[j], v));
      }
  } else {
    m.draw_uniform(s, count, theta.data());
  }
  std::vector<double> ep(count), eo(count);
  const int steps = m.opt.sample_polish_steps;
  parallel_for(count, [&](long k) {
    std::vector<double> pe, re;
    m.polish(theta.data() + k * n, Tc, steps, true, ep[k], eo[k], pe, re);
  }, 16, m.threads());
  const int n_turns = turns ? (int)m.turn_cols.size() : 0;  // Python's sample(): flips only, unless turns
  if (m.opt.sample_symmetries && (n_turns > 0 || !m.triples.empty()))
    spread_symmetries(theta.data(), count, n, m.canon.lower.data(), m.canon.upper.data(), m.turn_cols.data(),
                      n_turns, m.triples.data(), (int)m.triples.size(), splitmix(s) >> 1);
  std::vector<IKResult> out(count);
  for (int k = 0; k < count; ++k) {
    IKResult& r = out[k];
    r.q.resize(m.nq);
    r.joint_angles.resize(n);
    m.to_user(theta.data() + (size_t)k * n, r.joint_angles.data(), r.q.data());
    r.position_error = ep[k];
    r.orientation_error = eo[k];
    r.converged = m.in_spec_user(ep[k], eo[k]);
  }
  return out;
}

void Solver::solve_batch(const BatchRequest& request, BatchResult& result) {
  Impl::Work w;
  impl_->run(request, result, w);
}

void Solver::model_seeds(const double* Tc, const float* z, long B, long S, double* theta) {
  if (!impl_->net) throw InvalidArgument("this solver has no network (seeds = uniform)");
  std::vector<float> x((size_t)B * S * impl_->n_max);
  impl_->model_seeds(Tc, z, B, S, theta, x.data());
}

void Solver::to_canonical(const double* T, long B, double* Tc) const {
  require_poses(T, B);
  for (long b = 0; b < B; ++b) impl_->to_canonical(T + 16 * b, Tc + 16 * b);
}

const ImportedChain& Solver::chain() const { return impl_->src; }
const Chain& Solver::canonical() const { return impl_->canon; }
const SolverOptions& Solver::options() const { return impl_->opt; }
int Solver::n() const { return impl_->n; }
int Solver::nq() const { return impl_->nq; }
int Solver::n_max() const { return impl_->n_max; }
double Solver::scale() const { return impl_->scale; }
const double* Solver::base() const { return impl_->base; }
const double* Solver::flips() const { return impl_->flips.data(); }
const double* Solver::offsets() const { return impl_->offsets.data(); }
bool Solver::has_network() const { return impl_->net != nullptr; }
const char* Solver::isa() const { return impl_->net ? impl_->net->isa() : ""; }

}  // namespace morphik
