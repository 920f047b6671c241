// The one pybind11 file: numpy in, numpy out, shapes and finiteness checked here, GIL released in batches.
// Every binding checks the shape of every array argument before reading it and raises ValueError naming the
// argument, the expected shape and the shape it got.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "morphik/canonical.hpp"
#include "morphik/capsules.hpp"
#include "morphik/chain_solver.hpp"
#include "morphik/errors.hpp"
#include "morphik/dls.hpp"
#include "morphik/kinematics.hpp"
#include "morphik/onestep.hpp"
#include "morphik/parallel.hpp"
#include "morphik/pipeline.hpp"
#include "morphik/symmetry.hpp"
#include "morphik/weights.hpp"

namespace py = pybind11;
using namespace morphik;
using Arr = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IntArr = py::array_t<long long, py::array::c_style | py::array::forcecast>;
using Arr32 = py::array_t<float, py::array::c_style | py::array::forcecast>;
using BoolArr = py::array_t<bool, py::array::c_style | py::array::forcecast>;

namespace {

void require(bool ok, const std::string& msg) {
  if (!ok) throw py::value_error(msg);
}

// One expected dimension: a size (or kAny) and the name it goes by in messages ("B", "n", "N", or "").
constexpr py::ssize_t kAny = -1;
struct Dim {
  py::ssize_t size;
  const char* label = "";
  Dim(py::ssize_t s) : size(s) {}  // NOLINT: a plain size converts implicitly
  Dim(py::ssize_t s, const char* l) : size(s), label(l) {}
};

std::string shape_text(const py::array& a) {
  std::string got = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) got += std::to_string(a.shape(i)) + (i + 1 < a.ndim() ? ", " : "");
  return got + (a.ndim() == 1 ? ",)" : ")");
}

// Raises ValueError "<name> must have shape (B, n=7), got (2, 6)" unless a has exactly that shape.
void require_shape(const py::array& a, std::initializer_list<Dim> shape, const char* name) {
  bool ok = a.ndim() == (py::ssize_t)shape.size();
  int k = 0;
  std::string want = "(";
  for (const Dim& d : shape) {
    if (ok && d.size != kAny && a.shape(k) != d.size) ok = false;
    const std::string size = d.size == kAny ? std::string() : std::to_string(d.size);
    std::string item = *d.label ? std::string(d.label) + (size.empty() ? "" : "=" + size) : size;
    want += item + (k + 1 < (int)shape.size() ? ", " : (shape.size() == 1 ? "," : ""));
    ++k;
  }
  want += ")";
  if (!ok) throw py::value_error(std::string(name) + " must have shape " + want + ", got " + shape_text(a));
}

void require_finite(const Arr& a, const char* name) {
  const double* d = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(d[i])) throw py::value_error(std::string(name) + " contains NaN or inf");
}

// Limits may be infinite (no limit) but not NaN, and lower <= upper entry by entry.
void require_limits(const Arr& lower, const Arr& upper) {
  const double *lo = lower.data(), *hi = upper.data();
  for (py::ssize_t i = 0; i < lower.size(); ++i) {
    require(!std::isnan(lo[i]) && !std::isnan(hi[i]), "lower and upper must not contain NaN");
    require(lo[i] <= hi[i], "lower must not exceed upper (entry " + std::to_string(i) + ")");
  }
}

void require_number(double x, bool nonnegative, const char* name) {
  require(!std::isnan(x), std::string(name) + " must not be NaN");
  if (nonnegative) require(x >= 0.0, std::string(name) + " must be >= 0");
}

// Lines p_k + t w_k of a chain's axes, w and p (n,3), finite, and a tolerance >= 0 (flip_triples, triples_meet).
void require_axis_lines(const Arr& w, const Arr& p, double tol) {
  require_shape(w, {{kAny, "n"}, 3}, "w");
  require_shape(p, {{w.shape(0), "n"}, 3}, "p");
  require_finite(w, "w");
  require_finite(p, "p");
  require_number(tol, true, "tol");
}

ChainView chain_of(const Arr& w, const Arr& p, const Arr& M) {
  require_shape(w, {{kAny, "n"}, 3}, "w");
  const int n = (int)w.shape(0);
  require(n >= 1 && n <= kMaxJoints, "a chain needs 1 to " + std::to_string(kMaxJoints) + " joints, got " + std::to_string(n));
  require_shape(p, {{n, "n"}, 3}, "p");
  require_shape(M, {4, 4}, "M");
  require_finite(w, "w");
  require_finite(p, "p");
  require_finite(M, "M");
  return ChainView{n, w.data(), p.data(), M.data()};
}

py::ssize_t batch_of(const Arr& q, int n, const char* name = "q") {
  require_shape(q, {{kAny, "B"}, {n, "n"}}, name);
  require_finite(q, name);
  return q.shape(0);
}

// Packed chains: item b is the chain of dof[b] joints in slot rows of w (B,N,3), p (B,N,3), M (B,4,4).
struct Packed {
  py::ssize_t B;
  int N;
  const double *w, *p, *M;
  const long long* dof;
  ChainView view(py::ssize_t b) const { return ChainView{(int)dof[b], w + b * N * 3, p + b * N * 3, M + b * 16}; }
};

Packed packed_of(const Arr& w, const Arr& p, const Arr& M, const IntArr& dof) {
  require_shape(w, {{kAny, "B"}, {kAny, "N"}, 3}, "w");
  const py::ssize_t B = w.shape(0);
  const int N = (int)w.shape(1);
  require(N >= 1 && N <= kMaxJoints, "packed chains need 1 to " + std::to_string(kMaxJoints) + " joint slots, got " + std::to_string(N));
  require_shape(p, {{B, "B"}, {N, "N"}, 3}, "p");
  require_shape(M, {{B, "B"}, 4, 4}, "M");
  require_shape(dof, {{B, "B"}}, "dof");
  require_finite(w, "w");
  require_finite(p, "p");
  require_finite(M, "M");
  for (py::ssize_t b = 0; b < B; ++b)
    require(dof.data()[b] >= 1 && dof.data()[b] <= N, "dof entries must lie in [1, N=" + std::to_string(N) + "]");
  return Packed{B, N, w.data(), p.data(), M.data(), dof.data()};
}

py::array_t<double> poses_out(py::ssize_t B) { return py::array_t<double>({B, (py::ssize_t)4, (py::ssize_t)4}); }

// q0 (B,N) has been checked by the caller against the chain(s).
py::tuple run_dls(const Packed* packed, const ChainView* single, const Arr& lower, const Arr& upper, const Arr& q0,
                  const Arr& targets, int steps, const DLSOptions& base, bool return_steps) {
  require(steps >= 0, "steps must be >= 0");
  require_number(base.damping, true, "damping");
  require_number(base.pos_weight, true, "pos_weight");
  require_number(base.rot_weight, true, "rot_weight");
  require_number(base.pos_tol, true, "pos_tol");
  require_number(base.rot_tol, true, "rot_tol");
  const py::ssize_t B = q0.shape(0);
  const int N = (int)q0.shape(1);
  require_shape(targets, {{B, "B"}, 4, 4}, "targets");
  require_finite(targets, "targets");
  require_finite(q0, "q0");
  if (packed) {
    require_shape(lower, {{B, "B"}, {N, "N"}}, "lower");
    require_shape(upper, {{B, "B"}, {N, "N"}}, "upper");
  } else {
    require_shape(lower, {{N, "n"}}, "lower");
    require_shape(upper, {{N, "n"}}, "upper");
  }
  require_limits(lower, upper);
  py::array_t<double> q({B, (py::ssize_t)N}), ep({B, (py::ssize_t)steps + 1}), eo({B, (py::ssize_t)steps + 1});
  py::array_t<long long> taken(B);
  std::copy(q0.data(), q0.data() + B * N, q.mutable_data());
  double *qd = q.mutable_data(), *epd = ep.mutable_data(), *eod = eo.mutable_data();
  long long* td = taken.mutable_data();
  const double *lo = lower.data(), *hi = upper.data(), *Td = targets.data();
  DLSOptions opt = base;
  opt.steps = steps;
  {
    py::gil_scoped_release release;
    parallel_for(B, [&](long b) {
      const ChainView c = packed ? packed->view(b) : *single;
      const long off = packed ? b * N : 0;
      td[b] = dls(c, lo + off, hi + off, qd + b * N, pose_from(Td + 16 * b), opt, epd + b * (steps + 1),
                  eod + b * (steps + 1));
    }, 64);
  }
  if (return_steps) return py::make_tuple(q, ep, eo, taken);
  return py::make_tuple(q, ep, eo);
}

DLSOptions dls_options(double damping, double pos_weight, double rot_weight, bool adaptive, double pos_tol,
                       double rot_tol, bool active_set = false) {
  DLSOptions o;
  o.active_set = active_set;
  o.damping = damping;
  o.pos_weight = pos_weight;
  o.rot_weight = rot_weight;
  o.adaptive = adaptive;
  o.pos_tol = pos_tol;
  o.rot_tol = rot_tol;
  return o;
}

// Candidates theta (B,S,n) for targets (B,4,4): the pipeline's stages per target, over threads by target.
py::tuple run_pipeline(const ChainView& c, const Arr& lower, const Arr& upper, const Arr& theta, const Arr& targets,
                       const PipelineOptions& opt, double scale, std::uint64_t seed) {
  require_shape(theta, {{kAny, "B"}, {kAny, "S"}, {c.n, "n"}}, "theta");
  const py::ssize_t B = theta.shape(0), S = theta.shape(1);
  const int n = c.n;
  require(S >= 1, "theta needs at least one candidate per target");
  require_shape(targets, {{B, "B"}, 4, 4}, "targets");
  require_shape(lower, {{n, "n"}}, "lower");
  require_shape(upper, {{n, "n"}}, "upper");
  require_finite(theta, "theta");
  require_finite(targets, "targets");
  require_finite(lower, "lower");
  require_finite(upper, "upper");
  require_limits(lower, upper);
  require(opt.polish_steps >= 0 && opt.refine_steps >= 0 && opt.restarts >= 0 && opt.restart_rounds >= 0 &&
          opt.restart_steps >= 0 && opt.final_steps >= 0 && opt.refine_candidates >= 0 && opt.final_candidates >= 0 &&
          opt.restart_targets >= 0, "step counts must be >= 0");
  require(opt.restart_share >= 0 && opt.restart_share <= 1, "restart_share must be in [0, 1]");
  require(opt.restart_yield >= 0 && opt.restart_yield <= 1, "restart_yield must be in [0, 1]");
  require_number(opt.dls.damping, true, "damping");
  require_number(opt.dls.pos_weight, true, "pos_weight");
  require_number(opt.dls.rot_weight, true, "rot_weight");
  require(opt.pos_spec > 0 && opt.rot_spec > 0, "pos_spec and rot_spec must be > 0");
  require(scale > 0 && std::isfinite(scale), "scale must be a positive number");
  py::array_t<double> th({B, S, (py::ssize_t)n}), ep({B, S}), eo({B, S}), sel({B, (py::ssize_t)n}), sep(B), seo(B);
  py::array_t<bool> ok({B, S}), sok(B);
  py::array_t<long long> pick(B);
  std::copy(theta.data(), theta.data() + B * S * n, th.mutable_data());
  double *thd = th.mutable_data(), *epd = ep.mutable_data(), *eod = eo.mutable_data(), *seld = sel.mutable_data();
  double *sepd = sep.mutable_data(), *seod = seo.mutable_data();
  bool *okd = ok.mutable_data(), *sokd = sok.mutable_data();
  long long* pd = pick.mutable_data();
  const double *lo = lower.data(), *hi = upper.data(), *Td = targets.data();
  {
    py::gil_scoped_release release;
    std::vector<Pose> poses(B);
    for (py::ssize_t b = 0; b < B; ++b) poses[b] = pose_from(Td + 16 * b);
    std::vector<Selected> picks(opt.select ? B : 0);
    solve_batch(c, lo, hi, thd, B, (int)S, poses.data(), opt, seed, epd, eod, okd, picks.data(), seld);
    for (py::ssize_t i = 0; i < B * S; ++i) epd[i] /= scale;
    for (py::ssize_t b = 0; b < (py::ssize_t)picks.size(); ++b) {
      pd[b] = picks[b].pick;
      sepd[b] = picks[b].ep / scale;
      seod[b] = picks[b].eo;
      sokd[b] = picks[b].ok;
    }
  }
  if (!opt.select) return py::make_tuple(th, ep, eo, ok);
  return py::make_tuple(th, ep, eo, ok, pick, sel, sep, seo, sok);
}

py::tuple run_collision(const Packed* packed, const ChainView* single, const Arr& q, const Arr& radii, double margin) {
  const py::ssize_t B = q.shape(0);
  const int N = (int)q.shape(1);
  if (packed) require_shape(radii, {{B, "B"}, {N, "N"}}, "radii");
  else require_shape(radii, {{N, "n"}}, "radii");
  require_finite(radii, "radii");
  require_number(margin, false, "margin");
  py::array_t<bool> hit(B);
  py::array_t<double> dist(B);
  bool* h = hit.mutable_data();
  double* d = dist.mutable_data();
  const double *qd = q.data(), *rd = radii.data();
  {
    py::gil_scoped_release release;
    parallel_for(B, [&](long b) {
      const ChainView c = packed ? packed->view(b) : *single;
      d[b] = self_collision_distance(c, qd + b * N, rd + (packed ? b * N : 0));
      h[b] = d[b] < margin;
    });
  }
  return py::make_tuple(hit, dist);
}

Vec3 point_of(const Arr& a, const char* name) {
  require_shape(a, {3}, name);
  require_finite(a, name);
  return Vec3(a.data()[0], a.data()[1], a.data()[2]);
}

// One-step network weights: float32 arrays, (in, out) matrices, per-layer and per-block arrays stacked.
void require_finite32(const Arr32& a, const char* name) {
  const float* d = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(d[i])) throw py::value_error(std::string(name) + " contains NaN or inf");
}


// The forward pass for one chain from a network's weights in one structure (the safetensors bytes of
// `morphik.learn.weights.weights_bytes`): parsed and checked (CheckpointError), the robot encoded in C++
// (encode_robot), as the Solver does.
std::unique_ptr<OneStepForward> make_onestep(const py::bytes& weights, const Arr& w, const Arr& p, const Arr& lower,
                                             const Arr& upper, const Arr& M, const std::string& isa, bool int8) {
  require_shape(lower, {{kAny, "n"}}, "lower");
  const py::ssize_t n = lower.shape(0);
  require_shape(w, {{n, "n"}, 3}, "w");
  require_shape(p, {{n, "n"}, 3}, "p");
  require_shape(upper, {{n, "n"}}, "upper");
  require_shape(M, {4, 4}, "M");
  for (const auto& [a, name] : {std::make_pair(&w, "w"), std::make_pair(&p, "p"), std::make_pair(&lower, "lower"),
                                std::make_pair(&upper, "upper"), std::make_pair(&M, "M")})
    require_finite(*a, name);
  Chain c;
  c.n = (int)n;
  c.w.assign(w.data(), w.data() + 3 * n);
  c.p.assign(p.data(), p.data() + 3 * n);
  c.lower.assign(lower.data(), lower.data() + n);
  c.upper.assign(upper.data(), upper.data() + n);
  std::copy(M.data(), M.data() + 16, c.M.begin());
  const std::string bytes = weights;
  const OneStepModel model = parse_weights(bytes.data(), bytes.size(), "<network>");
  return std::make_unique<OneStepForward>(encode_robot(model, c), isa, int8);
}


// morphik::Solver from the Python Solver's imported chain (arrays) and its options (keywords).
std::unique_ptr<Solver> make_solver(const Arr& w, const Arr& p, const Arr& lower, const Arr& upper, const Arr& M,
                                    int nq, const IntArr& idx_q, const BoolArr& continuous, const Arr& q_ref,
                                    const std::vector<std::string>& joint_names, const std::string& name,
                                    const std::string& base, const std::string& tip, const py::object& weights,
                                    const std::string& seeds, const py::dict& options) {
  require_shape(w, {{kAny, "n"}, 3}, "w");
  const py::ssize_t n = w.shape(0);
  require_shape(p, {{n, "n"}, 3}, "p");
  require_shape(lower, {{n, "n"}}, "lower");
  require_shape(upper, {{n, "n"}}, "upper");
  require_shape(M, {4, 4}, "M");
  require_shape(idx_q, {{n, "n"}}, "idx_q");
  require_shape(continuous, {{n, "n"}}, "continuous");
  require_shape(q_ref, {{nq, "nq"}}, "q_ref");
  if ((py::ssize_t)joint_names.size() != n)
    throw InvalidArgument("joint_names must hold n = " + std::to_string(n) + " names, got " +
                          std::to_string(joint_names.size()));
  ImportedChain ic;
  ic.chain.n = (int)n;
  ic.chain.w.assign(w.data(), w.data() + 3 * n);
  ic.chain.p.assign(p.data(), p.data() + 3 * n);
  ic.chain.lower.assign(lower.data(), lower.data() + n);
  ic.chain.upper.assign(upper.data(), upper.data() + n);
  std::copy(M.data(), M.data() + 16, ic.chain.M.begin());
  ic.map.nq = nq;
  ic.map.idx_q.assign(idx_q.data(), idx_q.data() + n);
  ic.map.continuous.assign(continuous.data(), continuous.data() + n);
  ic.map.q_ref = Eigen::Map<const Eigen::VectorXd>(q_ref.data(), nq);
  ic.map.joint_names = joint_names;
  ic.name = name;
  ic.base = base;
  ic.tip = tip;
  SolverOptions o;
  for (auto item : options) {
    const std::string k = py::str(item.first);
    const py::handle v = item.second;
    if (k == "position_tolerance") o.position_tolerance = v.cast<double>();
    else if (k == "orientation_tolerance") o.orientation_tolerance = v.cast<double>();
    else if (k == "position_weight") o.position_weight = v.cast<double>();
    else if (k == "orientation_weight") o.orientation_weight = v.cast<double>();
    else if (k == "damping") o.damping = v.cast<double>();
    else if (k == "refine_steps") o.refine_steps = v.cast<int>();
    else if (k == "refine_candidates") o.refine_candidates = v.cast<int>();
    else if (k == "restarts") o.restarts = v.cast<int>();
    else if (k == "restart_steps") o.restart_steps = v.cast<int>();
    else if (k == "restart_rounds") o.restart_rounds = v.cast<int>();
    else if (k == "final_steps") o.final_steps = v.cast<int>();
    else if (k == "final_candidates") o.final_candidates = v.cast<int>();
    else if (k == "restart_targets") o.restart_targets = v.cast<int>();
    else if (k == "restart_share") o.restart_share = v.cast<double>();
    else if (k == "restart_yield") o.restart_yield = v.cast<double>();
    else if (k == "early_stop") o.early_stop = v.cast<bool>();
    else if (k == "active_set") o.active_set = v.cast<bool>();
    else if (k == "lazy_polish") o.lazy_polish = v.cast<bool>();
    else if (k == "noise_scale") o.noise_scale = v.cast<double>();
    else if (k == "sample_noise_scale") o.sample_noise_scale = v.is_none() ? NAN : v.cast<double>();
    else if (k == "sample_symmetries") o.sample_symmetries = v.cast<bool>();
    else if (k == "samples") o.samples = v.cast<int>();
    else if (k == "polish_steps") o.polish_steps = v.cast<int>();
    else if (k == "sample_polish_steps") o.sample_polish_steps = v.cast<int>();
    else if (k == "seed") { if (!v.is_none()) o.seed = v.cast<std::uint64_t>(); }
    else if (k == "threads") o.threads = v.cast<int>();
    else if (k == "isa") o.isa = v.cast<std::string>();
    else if (k == "int8") o.int8 = v.cast<bool>();
    else throw InvalidArgument("unknown solver option '" + k + "'");
  }
  if (seeds == "uniform") {
    o.seeds = SeedSource::Uniform;
    return std::make_unique<Solver>(std::move(ic), o, OneStepModel{});
  }
  if (seeds != "model") throw InvalidArgument("seeds must be 'model' or 'uniform', got '" + seeds + "'");
  if (py::isinstance<py::bytes>(weights)) {  // a network handed over in memory (morphik.weights.weights_bytes)
    const std::string bytes = weights.cast<std::string>();
    return std::make_unique<Solver>(std::move(ic), o, parse_weights(bytes.data(), bytes.size(), "<network>"));
  }
  if (!weights.is_none()) o.weights = py::str(weights);
  return std::make_unique<Solver>(std::move(ic), o);
}

// A Python veto `admissible(q (nq,)) -> bool` asked from the solve's threads: the GIL taken per call; the first
// exception it raises is kept (that configuration and every later one count as rejected) and raised after the
// solve.
struct PyVeto {
  py::object fn;
  py::ssize_t nq = 0;
  std::exception_ptr error;
  static bool call(void* context, const double* q) {
    auto* v = static_cast<PyVeto*>(context);
    py::gil_scoped_acquire gil;
    if (v->error) return false;
    try {
      py::array_t<double> a(v->nq);
      std::copy(q, q + v->nq, a.mutable_data());
      return v->fn(a).cast<bool>();
    } catch (...) {
      v->error = std::current_exception();
      return false;
    }
  }
};

py::object run_solver(Solver& s, const Arr& targets, const py::object& noise, const py::object& seeds,
                     const py::object& q_init, const py::object& closest_to, int polish_steps, std::uint64_t stream,
                     int samples, const py::object& admissible) {
  require_shape(targets, {{kAny, "B"}, 4, 4}, "targets");
  const py::ssize_t B = targets.shape(0), n = s.n(), nq = s.nq();
  BatchRequest r;
  r.B = B;
  r.targets = targets.data();
  r.polish_steps = polish_steps;
  r.stream = stream;
  if (samples != 0) {  // the seed source's draws in C++, from `stream`
    if (!noise.is_none() || !seeds.is_none()) throw InvalidArgument("give noise, seeds or samples, not two of them");
    if (samples < 1) throw InvalidArgument("samples must be an integer >= 1, got " + std::to_string(samples));
    r.S = samples;
    r.draw = true;
  }
  Arr32 z;
  Arr th, qi, ct;
  if (!noise.is_none()) {
    z = noise.cast<Arr32>();
    require_shape(z, {{B, "B"}, {kAny, "S"}, {s.n_max(), "n_max"}}, "noise");
    require_finite32(z, "noise");
    r.S = (int)z.shape(1);
    r.noise = z.data();
  }
  if (!seeds.is_none()) {
    th = seeds.cast<Arr>();
    require_shape(th, {{B, "B"}, {kAny, "S"}, {n, "n"}}, "seeds");
    require_finite(th, "seeds");
    r.S = (int)th.shape(1);
    r.seeds = th.data();
  }
  if (!q_init.is_none()) {
    qi = q_init.cast<Arr>();
    if (qi.ndim() != 2 || qi.shape(1) != nq)
      throw InvalidArgument("q_init must have shape (B, nq=" + std::to_string(nq) + ") or (nq,), got " + shape_text(qi));
    r.q_init = qi.data();
    r.q_init_rows = (long)qi.shape(0);
  }
  if (!closest_to.is_none()) {
    ct = closest_to.cast<Arr>();
    if (ct.ndim() != 2 || ct.shape(1) != nq)
      throw InvalidArgument("closest_to must have shape (B, nq=" + std::to_string(nq) + ") or (nq,), got " +
                            shape_text(ct));
    r.closest_to = ct.data();
    r.closest_rows = (long)ct.shape(0);
  }
  PyVeto veto;
  if (!admissible.is_none()) {
    if (!PyCallable_Check(admissible.ptr())) throw InvalidArgument("admissible must be a callable q -> bool");
    veto.fn = admissible;
    veto.nq = nq;
    r.admissible = &PyVeto::call;
    r.admissible_context = &veto;
  }
  BatchResult out;
  {
    py::gil_scoped_release release;
    s.solve_batch(r, out);
  }
  if (veto.error) std::rethrow_exception(veto.error);
  auto arr = [](const std::vector<double>& v, std::vector<py::ssize_t> shape) {
    py::array_t<double> a(shape);
    std::copy(v.begin(), v.end(), a.mutable_data());
    return a;
  };
  auto flags = [](const std::vector<unsigned char>& v, std::vector<py::ssize_t> shape) {
    py::array_t<bool> a(shape);
    std::copy(v.begin(), v.end(), a.mutable_data());
    return a;
  };
  if (out.S < 0) return py::none();  // q_init alone did not answer: seeds needed
  const py::ssize_t S = out.S;
  py::object cand = py::none();
  if (!out.shortcut)
    cand = py::make_tuple(arr(out.theta, {B, S, n}), arr(out.cand_position_error, {B, S}),
                          arr(out.cand_orientation_error, {B, S}), flags(out.cand_converged, {B, S}));
  return py::make_tuple(arr(out.q, {B, nq}), arr(out.angles, {B, n}), arr(out.position_error, {B}),
                        arr(out.orientation_error, {B}), flags(out.converged, {B}), cand);
}
}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "morphik's C++ core: POE kinematics, canonical form, DLS polishing, capsule self-collision";

  m.def("solver_defaults", [] {
    const SolverOptions o;
    py::dict d;
    d["position_tolerance"] = o.position_tolerance;
    d["orientation_tolerance"] = o.orientation_tolerance;
    d["position_weight"] = o.position_weight;
    d["orientation_weight"] = o.orientation_weight;
    d["damping"] = o.damping;
    d["refine_steps"] = o.refine_steps;
    d["refine_candidates"] = o.refine_candidates;
    d["restarts"] = o.restarts;
    d["restart_steps"] = o.restart_steps;
    d["restart_rounds"] = o.restart_rounds;
    d["final_steps"] = o.final_steps;
    d["final_candidates"] = o.final_candidates;
    d["restart_targets"] = o.restart_targets;
    d["restart_share"] = o.restart_share;
    d["restart_yield"] = o.restart_yield;
    d["early_stop"] = o.early_stop;
    d["active_set"] = o.active_set;
    d["lazy_polish"] = o.lazy_polish;
    d["noise_scale"] = o.noise_scale;
    d["sample_noise_scale"] = o.sample_noise_scale;
    d["sample_symmetries"] = o.sample_symmetries;
    d["polish_steps"] = o.polish_steps;
    d["sample_polish_steps"] = o.sample_polish_steps;
    d["int8"] = o.int8;
    d["model_samples"] = kModelSamples;
    d["uniform_samples"] = kUniformSamples;
    return d;
  }, "The C++ SolverOptions' defaults and the seeds per solve (model_samples, uniform_samples): the one source\n"
     "of the Python SolverOptions' defaults.");
  m.def("set_num_threads", &set_num_threads, py::arg("n"), "Threads used by batched calls (default: all cores).");
  m.def("get_num_threads", &num_threads, "Threads used by batched calls.");

  m.def("fk", [](const Arr& w, const Arr& p, const Arr& M, const Arr& q) {
    const ChainView c = chain_of(w, p, M);
    const py::ssize_t B = batch_of(q, c.n);
    auto out = poses_out(B);
    double* o = out.mutable_data();
    const double* qd = q.data();
    py::gil_scoped_release release;
    parallel_for(B, [&](long b) { pose_to(fk(c, qd + b * c.n), o + 16 * b); }, 2048);
    return out;
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("q"), "Tool poses (B,4,4) for q (B,n).");

  m.def("fk_jacobian", [](const Arr& w, const Arr& p, const Arr& M, const Arr& q) {
    const ChainView c = chain_of(w, p, M);
    const py::ssize_t B = batch_of(q, c.n);
    auto T = poses_out(B);
    py::array_t<double> J({B, (py::ssize_t)6, (py::ssize_t)c.n});
    double *To = T.mutable_data(), *Jo = J.mutable_data();
    const double* qd = q.data();
    {
      py::gil_scoped_release release;
      parallel_for(B, [&](long b) { pose_to(fk_jacobian(c, qd + b * c.n, Jo + b * 6 * c.n), To + 16 * b); }, 2048);
    }
    return py::make_tuple(T, J);
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("q"),
     "(T (B,4,4), J (B,6,n)); J rows [v; omega] of the tool point in the base frame (LOCAL_WORLD_ALIGNED).");

  m.def("link_points", [](const Arr& w, const Arr& p, const Arr& M, const Arr& q) {
    const ChainView c = chain_of(w, p, M);
    const py::ssize_t B = batch_of(q, c.n);
    py::array_t<double> out({B, (py::ssize_t)c.n + 1, (py::ssize_t)3});
    double* o = out.mutable_data();
    const double* qd = q.data();
    py::gil_scoped_release release;
    parallel_for(B, [&](long b) { link_points(c, qd + b * c.n, o + b * 3 * (c.n + 1)); }, 2048);
    return out;
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("q"), "Moved axis points then the tool: (B, n+1, 3).");

  m.def("solve_candidates", [](const Arr& w, const Arr& p, const Arr& M, const Arr& lower, const Arr& upper,
                               const Arr& theta, const Arr& targets, int polish_steps, double damping,
                               double pos_weight, double rot_weight, double pos_spec, double rot_spec, bool early_stop,
                               int refine_steps, int refine_candidates, int restarts, int restart_rounds,
                               int restart_steps, int final_steps, bool select, double scale, std::uint64_t seed,
                               int final_candidates, int restart_targets, double restart_share,
                               double restart_yield, bool lazy, bool active_set) {
    const ChainView c = chain_of(w, p, M);
    PipelineOptions opt;
    // early stop at the spec tolerances (a part of weight 0 counts as met); tolerances 0 turn it off
    opt.dls = dls_options(damping, pos_weight, rot_weight, true, early_stop ? pos_spec : 0.0,
                          early_stop ? rot_spec : 0.0, active_set);
    opt.pos_spec = pos_spec;
    opt.rot_spec = rot_spec;
    opt.polish_steps = polish_steps;
    opt.refine_steps = refine_steps;
    opt.refine_candidates = refine_candidates;
    opt.restarts = restarts;
    opt.restart_rounds = restart_rounds;
    opt.restart_steps = restart_steps;
    opt.final_steps = final_steps;
    opt.final_candidates = final_candidates;
    opt.restart_targets = restart_targets;
    opt.restart_share = restart_share;
    opt.restart_yield = restart_yield;
    opt.select = select;
    opt.lazy = lazy;
    return run_pipeline(c, lower, upper, theta, targets, opt, scale, seed);
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("lower"), py::arg("upper"), py::arg("theta"),
     py::arg("targets"), py::kw_only(), py::arg("polish_steps"), py::arg("damping"), py::arg("pos_weight"),
     py::arg("rot_weight"), py::arg("pos_spec"), py::arg("rot_spec"), py::arg("early_stop"), py::arg("refine_steps"),
     py::arg("refine_candidates"), py::arg("restarts"), py::arg("restart_rounds"), py::arg("restart_steps"),
     py::arg("final_steps"), py::arg("select") = true, py::arg("scale") = 1.0, py::arg("seed") = 0,
     py::arg("final_candidates") = PipelineOptions{}.final_candidates,
     py::arg("restart_targets") = PipelineOptions{}.restart_targets,
     py::arg("restart_share") = PipelineOptions{}.restart_share,
     py::arg("restart_yield") = PipelineOptions{}.restart_yield, py::arg("lazy") = false,
     py::arg("active_set") = SolverOptions{}.active_set,
     "The candidate stages of a solve per target (polish, refine, uniform restarts, select, final polish) on\n"
     "canonical candidates theta (B,S,n) towards targets (B,4,4); tolerances pos_spec (chain units), rot_spec [rad].\n"
     "Returns (theta (B,S,n), pos_err (B,S), rot_err (B,S), ok (B,S)) and, with select, (pick (B,), selected (B,n),\n"
     "pos_err (B,), rot_err (B,), ok (B,)); position errors divided by `scale` (the canonical chain's units -> the\n"
     "robot's). Restart draws follow `seed` (per target, independent of the thread count). The final polish runs\n"
     "up to final_steps steps towards machine precision on the best in-spec candidate, then on the next ones (up to\n"
     "final_candidates) while it stops short; the targets no candidate reached get restarts in chunks of\n"
     "max(restart_targets, ceil(restart_share * B)), nearest to spec first, the next chunk only while at least\n"
     "restart_yield of the last one got solved. lazy (with select): the seeds polished best first by their own\n"
     "errors, the first in spec that polishes to machine precision selected at once, the others left as seeded.\n"
     "active_set: every DLS step freezes the joints at a limit that it pushes outwards (the final polish always).");

  m.def("dls", [](const Arr& w, const Arr& p, const Arr& M, const Arr& lower, const Arr& upper, const Arr& q0,
                  const Arr& targets, int steps, double damping, double pos_weight, double rot_weight, bool adaptive,
                  double pos_tol, double rot_tol, bool return_steps, bool active_set) {
    const ChainView c = chain_of(w, p, M);
    batch_of(q0, c.n, "q0");
    return run_dls(nullptr, &c, lower, upper, q0, targets, steps,
                   dls_options(damping, pos_weight, rot_weight, adaptive, pos_tol, rot_tol, active_set), return_steps);
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("lower"), py::arg("upper"), py::arg("q0"), py::arg("targets"),
     py::arg("steps") = DLSOptions{}.steps, py::arg("damping") = DLSOptions{}.damping,
     py::arg("pos_weight") = 1.0, py::arg("rot_weight") = 1.0,
     py::arg("adaptive") = true, py::kw_only(), py::arg("pos_tol") = 0.0, py::arg("rot_tol") = 0.0,
     py::arg("return_steps") = false, py::arg("active_set") = false,
     "Damped least squares: (q (B,n), pos_err (B,steps+1), rot_err (B,steps+1)), plus steps_taken (B,) int64 with\n"
     "return_steps=True. A sample stops early once pos_err < pos_tol and rot_err < rot_tol (a part with weight 0\n"
     "counts as met); both 0 (the default) turns early stop off. q stays within [lower, upper] exactly. With\n"
     "active_set, a joint at a limit that a step pushes outwards sits that step out (the step solved again without\n"
     "it) instead of being clamped after a step that counted on it.");

  m.def("self_collision", [](const Arr& w, const Arr& p, const Arr& M, const Arr& q, const Arr& radii, double margin) {
    const ChainView c = chain_of(w, p, M);
    batch_of(q, c.n);
    return run_collision(nullptr, &c, q, radii, margin);
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("q"), py::arg("radii"), py::arg("margin") = 0.0,
     "Capsule self-collision: (collides (B,) bool, min_distance (B,)).");

  m.def("segment_distance", [](const Arr& a0, const Arr& a1, const Arr& b0, const Arr& b1) {
    return segment_distance(point_of(a0, "a0"), point_of(a1, "a1"), point_of(b0, "b0"), point_of(b1, "b1"));
  }, py::arg("a0"), py::arg("a1"), py::arg("b0"), py::arg("b1"), "Distance between segments [a0,a1] and [b0,b1] (each (3,)).");

  m.def("canonicalize", [](const Arr& w, const Arr& p, const Arr& lower, const Arr& upper, const Arr& M) {
    const ChainView c = chain_of(w, p, M);
    require_shape(lower, {{c.n, "n"}}, "lower");
    require_shape(upper, {{c.n, "n"}}, "upper");
    require_finite(lower, "lower");
    require_finite(upper, "upper");
    require_limits(lower, upper);
    CanonicalResult r;
    try {
      r = canonicalize(c, lower.data(), upper.data());
    } catch (const std::invalid_argument& e) {
      throw py::value_error(e.what());
    }
    const py::ssize_t n = r.n;
    auto vec = [](const std::vector<double>& v, std::vector<py::ssize_t> shape) {
      py::array_t<double> a(shape);
      std::copy(v.begin(), v.end(), a.mutable_data());
      return a;
    };
    auto mat = [](const double* d) {
      py::array_t<double> a({(py::ssize_t)4, (py::ssize_t)4});
      std::copy(d, d + 16, a.mutable_data());
      return a;
    };
    py::dict out;
    out["w"] = vec(r.w, {n, 3});
    out["p"] = vec(r.p, {n, 3});
    out["lower"] = vec(r.lower, {n});
    out["upper"] = vec(r.upper, {n});
    out["M"] = mat(r.M);
    out["base"] = mat(r.base);
    out["flips"] = vec(r.flips, {n});
    out["offsets"] = vec(r.offsets, {n});
    out["scale"] = r.scale;
    return out;
  }, py::arg("w"), py::arg("p"), py::arg("lower"), py::arg("upper"), py::arg("M"),
     "Canonical form: dict(w, p, lower, upper, M, base, flips, offsets, scale).");

  m.def("pose_defects", [](const Arr& T, double rot_tol, double bottom_tol) {
    require_shape(T, {{kAny, "B"}, 4, 4}, "T");
    const py::ssize_t B = T.shape(0);
    py::array_t<signed char> out(B);
    signed char* o = out.mutable_data();
    const double* t = T.data();
    for (py::ssize_t b = 0; b < B; ++b) o[b] = pose_defect(t + 16 * b, rot_tol, bottom_tol);
    return out;
  }, py::arg("T"), py::arg("rot_tol"), py::arg("bottom_tol"),
     "Per matrix of T (B,4,4): 0 a rigid transform, 1 NaN/inf entries, 2 a bottom row off [0,0,0,1] by more\n"
     "than bottom_tol, 3 a 3x3 block with |R R^T - I| or |det R - 1| above rot_tol (int8 (B,)).");

  m.def("flip_triples", [](const Arr& w, const Arr& p, double tol) {
    require_axis_lines(w, p, tol);
    Chain c;
    c.n = (int)w.shape(0);
    c.w.assign(w.data(), w.data() + w.size());
    c.p.assign(p.data(), p.data() + p.size());
    py::list out;
    for (const Flip& f : flip_triples(c, tol)) out.append(py::make_tuple(f.first, f.mirror));
    return out;
  }, py::arg("w"), py::arg("p"), py::arg("tol") = 1e-9,
     "The flip triples of the chain with unit axes w (n,3) through points p (n,3) at its zero configuration:\n"
     "[(first, mirror)], every triple of consecutive axes through one point within tol (the chain's length unit)\n"
     "with the middle axis perpendicular to the other two (within tol rad), overlapping ones included; the flip is\n"
     "(a + pi, mirror - b, c + pi) (cpp/include/morphik/symmetry.hpp).");

  m.def("triples_meet", [](const Arr& w, const Arr& p, double tol) {
    require_axis_lines(w, p, tol);
    const py::ssize_t n = w.shape(0), T = n > 2 ? n - 2 : 0;
    py::array_t<bool> out(T);
    bool* o = out.mutable_data();
    for (py::ssize_t i = 0; i < T; ++i) o[i] = lines_meet(w.data() + 3 * i, p.data() + 3 * i, tol);
    return out;
  }, py::arg("w"), py::arg("p"), py::arg("tol"),
     "For each triple of consecutive lines p_k + t w_k (w, p (n,3)), whether they pass through one point within\n"
     "tol (the least-squares point's distance to each line; three parallel lines meet only where they coincide):\n"
     "bool (n-2,) (cpp/include/morphik/symmetry.hpp, the test that flip_triples uses).");

  m.def("spread_symmetries", [](const Arr& theta, const Arr& lower, const Arr& upper, const IntArr& turn_cols,
                                 const IntArr& flip_first, const Arr& flip_mirror, std::uint64_t seed) {
    require_shape(lower, {{kAny, "n"}}, "lower");
    const py::ssize_t n = lower.shape(0);
    require_shape(upper, {{n, "n"}}, "upper");
    require_shape(theta, {{kAny, "K"}, {n, "n"}}, "theta");
    require_limits(lower, upper);
    require_shape(turn_cols, {{kAny, "turns"}}, "turn_cols");
    require_shape(flip_first, {{kAny, "flips"}}, "flip_first");
    require_shape(flip_mirror, {{flip_first.shape(0), "flips"}}, "flip_mirror");
    require_finite(flip_mirror, "flip_mirror");
    std::vector<int> cols(turn_cols.data(), turn_cols.data() + turn_cols.size());
    for (int c : cols) require(c >= 0 && c < n, "turn_cols: a joint index out of range");
    std::vector<Flip> flips;
    for (py::ssize_t f = 0; f < flip_first.size(); ++f) {
      const long long first = flip_first.data()[f];
      require(first >= 0 && first + 2 < n, "flip_first: a triple out of range");
      flips.push_back({(int)first, flip_mirror.data()[f]});
    }
    py::array_t<double> out({theta.shape(0), n});
    std::copy(theta.data(), theta.data() + theta.size(), out.mutable_data());
    spread_symmetries(out.mutable_data(), (long)theta.shape(0), (int)n, lower.data(), upper.data(), cols.data(),
                      (int)cols.size(), flips.data(), (int)flips.size(), seed);
    return out;
  }, py::arg("theta"), py::arg("lower"), py::arg("upper"), py::arg("turn_cols"), py::arg("flip_first"),
     py::arg("flip_mirror"), py::arg("seed"),
     "theta (K, n) mapped at random through whole turns of `turn_cols` and the flips of the triples starting\n"
     "at `flip_first` (middle angle mirror - b, `flip_mirror`), within [lower, upper]; a new array. Row k draws\n"
     "from its own stream of `seed`.");

  m.def("reach", [](const Arr& w, const Arr& p, const Arr& M) { return reach(chain_of(w, p, M)); },
        py::arg("w"), py::arg("p"), py::arg("M"), "Canonical path length (axis points then tool).");

  m.def("fk_packed", [](const Arr& w, const Arr& p, const Arr& M, const IntArr& dof, const Arr& q) {
    const Packed pk = packed_of(w, p, M, dof);
    require_shape(q, {{pk.B, "B"}, {pk.N, "N"}}, "q");
    require_finite(q, "q");
    auto out = poses_out(pk.B);
    double* o = out.mutable_data();
    const double* qd = q.data();
    py::gil_scoped_release release;
    parallel_for(pk.B, [&](long b) { pose_to(fk(pk.view(b), qd + b * pk.N), o + 16 * b); }, 2048);
    return out;
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("dof"), py::arg("q"), "FK of packed chains, one q each.");

  m.def("dls_packed", [](const Arr& w, const Arr& p, const Arr& M, const IntArr& dof, const Arr& lower,
                         const Arr& upper, const Arr& q0, const Arr& targets, int steps, double damping,
                         double pos_weight, double rot_weight, bool adaptive, double pos_tol, double rot_tol,
                         bool return_steps) {
    const Packed pk = packed_of(w, p, M, dof);
    require_shape(q0, {{pk.B, "B"}, {pk.N, "N"}}, "q0");
    return run_dls(&pk, nullptr, lower, upper, q0, targets, steps,
                   dls_options(damping, pos_weight, rot_weight, adaptive, pos_tol, rot_tol), return_steps);
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("dof"), py::arg("lower"), py::arg("upper"), py::arg("q0"),
     py::arg("targets"), py::arg("steps") = DLSOptions{}.steps, py::arg("damping") = DLSOptions{}.damping,
     py::arg("pos_weight") = 1.0,
     py::arg("rot_weight") = 1.0, py::arg("adaptive") = true, py::kw_only(), py::arg("pos_tol") = 0.0,
     py::arg("rot_tol") = 0.0, py::arg("return_steps") = false,
     "DLS of packed chains, one start and target each (options and outputs as dls).");

  m.def("self_collision_packed", [](const Arr& w, const Arr& p, const Arr& M, const IntArr& dof, const Arr& q,
                                    const Arr& radii, double margin) {
    const Packed pk = packed_of(w, p, M, dof);
    require_shape(q, {{pk.B, "B"}, {pk.N, "N"}}, "q");
    require_finite(q, "q");
    return run_collision(&pk, nullptr, q, radii, margin);
  }, py::arg("w"), py::arg("p"), py::arg("M"), py::arg("dof"), py::arg("q"), py::arg("radii"), py::arg("margin") = 0.0,
     "Capsule self-collision of packed chains, one q each.");

  py::class_<OneStepForward>(m, "_OneStepForward",
      "The one-step network's forward pass for one chain (morphik.solve.fastpath.FastOneStep's C++ backend),\n"
      "from the network's weights as safetensors bytes (morphik.learn.weights.weights_bytes) and the chain\n"
      "(w, p (n,3), lower, upper (n,), M (4,4)): the robot is encoded here, as the Solver does. isa: auto (the\n"
      "fastest this CPU runs), generic, avx2 or avx512; int8: one target's pass on int8 weights.")
      .def(py::init(&make_onestep), py::arg("weights"), py::arg("w"), py::arg("p"), py::arg("lower"),
           py::arg("upper"), py::arg("M"), py::kw_only(), py::arg("isa") = "auto", py::arg("int8") = false)
      .def_property_readonly("n_max", [](const OneStepForward& f) { return f.size().n_max; })
      .def_property_readonly("n_mod", [](const OneStepForward& f) { return f.size().n_mod(); })
      .def_property_readonly("isa", [](const OneStepForward& f) { return std::string(f.isa()); },
                             "The instruction set of the kernels in use: generic, avx2 or avx512.")
      .def_static("available_isas", [] {
        py::list out;
        for (const std::string& isa : OneStepForward::available_isas()) out.append(isa);
        return out;
      },
                  "Instruction sets compiled in that this CPU runs, best last (isa='auto' takes the last).")
      .def("modulation", [](const OneStepForward& f, const Arr& Tc) {
        require_shape(Tc, {{kAny, "B"}, 4, 4}, "Tc");
        require_finite(Tc, "Tc");
        const py::ssize_t B = Tc.shape(0);
        py::array_t<float> ada({B, (py::ssize_t)f.size().n_mod()});
        float* a = ada.mutable_data();
        const double* T = Tc.data();
        py::gil_scoped_release release;
        f.modulation(T, B, a);
        return ada;
      }, py::arg("Tc"), "AdaLN modulation (B, n_mod) float32 of canonical targets Tc (B, 4, 4).")
      .def("forward", [](const OneStepForward& f, const Arr& Tc, const Arr32& z) {
        require_shape(Tc, {{kAny, "B"}, 4, 4}, "Tc");
        const py::ssize_t B = Tc.shape(0), n_max = f.size().n_max;
        require_shape(z, {{B, "B"}, {kAny, "S"}, {n_max, "n_max"}}, "z");
        require_finite(Tc, "Tc");
        require_finite32(z, "z");
        const py::ssize_t S = z.shape(1);
        py::array_t<float> out({B, S, n_max});
        float* o = out.mutable_data();
        const double* T = Tc.data();
        const float* zd = z.data();
        py::gil_scoped_release release;
        f.forward(T, zd, B, S, o);
        return out;
      }, py::arg("Tc"), py::arg("z"),
         "Normalised joint values (B, S, n_max) float32, unclamped, for canonical targets Tc (B, 4, 4) and noise\n"
         "z (B, S, n_max); large batches are split over get_num_threads() threads.")
      .def("angles", [](const OneStepForward& f, const Arr& Tc, const Arr32& z, const Arr& lower, const Arr& upper) {
        require_shape(Tc, {{kAny, "B"}, 4, 4}, "Tc");
        const py::ssize_t B = Tc.shape(0), n_max = f.size().n_max;
        require_shape(z, {{B, "B"}, {kAny, "S"}, {n_max, "n_max"}}, "z");
        require(lower.ndim() == 1 && lower.shape(0) >= 1 && lower.shape(0) <= n_max,
                "lower must have shape (n,) with 1 <= n <= n_max, got " + shape_text(lower));
        const py::ssize_t n = lower.shape(0);
        require_shape(upper, {{n, "n"}}, "upper");
        require_finite(Tc, "Tc");
        require_finite32(z, "z");
        require_finite(lower, "lower");
        require_finite(upper, "upper");
        require_limits(lower, upper);
        const py::ssize_t S = z.shape(1);
        std::vector<float> x((size_t)(B * S * n_max));
        py::array_t<double> out({B, S, n});
        double* o = out.mutable_data();
        const double *lo = lower.data(), *hi = upper.data();
        {
          py::gil_scoped_release release;
          f.forward(Tc.data(), z.data(), B, S, x.data());
          for (py::ssize_t r = 0; r < B * S; ++r)
            for (py::ssize_t j = 0; j < n; ++j) {  // mid + half * x, clamped: the limits map [-1, 1]
              const double v = 0.5 * (lo[j] + hi[j]) + 0.5 * (hi[j] - lo[j]) * (double)x[r * n_max + j];
              o[r * n + j] = std::max(lo[j], std::min(hi[j], v));
            }
        }
        return out;
      }, py::arg("Tc"), py::arg("z"), py::arg("lower"), py::arg("upper"),
         "forward mapped to joint angles (B, S, n) float64: the first n normalised values x as\n"
         "(lower + upper) / 2 + (upper - lower) / 2 * x, clamped to [lower, upper] (the seeds of one solve).");

  // morphik::Error subclasses -> morphik.errors (the classes are looked up when an error is raised)
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const morphik::Error& e) {
      const char* cls = dynamic_cast<const morphik::UnsupportedJoint*>(&e) ? "UnsupportedJoint"
                        : dynamic_cast<const morphik::UnknownFrame*>(&e)   ? "UnknownFrame"
                        : dynamic_cast<const morphik::InvalidChain*>(&e)   ? "InvalidChain"
                        : dynamic_cast<const morphik::InvalidTarget*>(&e)  ? "InvalidTarget"
                        : dynamic_cast<const morphik::InvalidArgument*>(&e) ? "InvalidArgument"
                        : dynamic_cast<const morphik::CheckpointError*>(&e) ? "CheckpointError"
                                                                             : "MorphikError";
      py::object errors = py::module_::import("morphik.errors");
      py::object exc = errors.attr(cls)(e.what());
      if (auto* j = dynamic_cast<const morphik::UnsupportedJoint*>(&e)) {
        exc.attr("joint") = j->joint;
        exc.attr("kind") = j->kind;
      } else if (auto* f = dynamic_cast<const morphik::UnknownFrame*>(&e)) {
        exc.attr("frame") = f->frame;
        exc.attr("role") = f->role;
      } else if (auto* c = dynamic_cast<const morphik::CheckpointError*>(&e)) {
        exc.attr("path") = c->path;
      }
      PyErr_SetObject(exc.get_type().ptr(), exc.ptr());
    }
  });

  py::class_<Solver>(m, "Solver",
      "morphik::Solver (cpp/include/morphik/chain_solver.hpp) over an imported chain: the stages of a solve after\n"
      "the import, in one call. Built by morphik.Solver; `weights` are a network's bytes in the C++ weights format\n"
      "(morphik.weights.weights_bytes), a weights file path, or None (the shipped prior); seeds 'model' or\n"
      "'uniform'; options: the SolverOptions fields by name.")
      .def(py::init(&make_solver), py::arg("w"), py::arg("p"), py::arg("lower"), py::arg("upper"), py::arg("M"),
           py::arg("nq"), py::arg("idx_q"), py::arg("continuous"), py::arg("q_ref"), py::arg("joint_names"),
           py::arg("name"), py::arg("base"), py::arg("tip"), py::kw_only(), py::arg("weights") = py::none(),
           py::arg("seeds") = "model", py::arg("options") = py::dict())
      .def("solve", &run_solver, py::arg("targets"), py::kw_only(), py::arg("noise") = py::none(),
           py::arg("seeds") = py::none(), py::arg("q_init") = py::none(), py::arg("closest_to") = py::none(),
           py::arg("polish_steps") = PipelineOptions{}.polish_steps, py::arg("stream") = 0, py::arg("samples") = 0,
           py::arg("admissible") = py::none(),
           "B targets (B,4,4) in the base frame, with the prior's noise (B,S,n_max) float32 (temperature applied)\n"
           "or canonical seeds (B,S,n), or `samples` S seeds per target drawn here from `stream` by the seed\n"
           "source (the prior's noise at noise_scale, or uniform within the limits); q_init / closest_to\n"
           "(rows, nq) with rows 1 or B; admissible: a veto q (nq,) -> bool asked of in-spec configurations (e.g.\n"
           "self-collision), False: not converged in any stage. With q_init and neither\n"
           "noise nor seeds: the q_init shortcut alone, None where it does not answer. Returns (q (B,nq),\n"
           "joint_angles (B,n), pos_err (B,), rot_err (B,), converged (B,), candidates) with candidates None on\n"
           "the q_init shortcut, else (theta (B,S',n) canonical, pos_err (B,S'), rot_err (B,S'), converged (B,S')).")
      .def("model_seeds", [](Solver& s, const Arr& Tc, const Arr32& z) {
        require_shape(Tc, {{kAny, "B"}, 4, 4}, "Tc");
        const py::ssize_t B = Tc.shape(0);
        require_shape(z, {{B, "B"}, {kAny, "S"}, {s.n_max(), "n_max"}}, "z");
        require_finite(Tc, "Tc");
        require_finite32(z, "z");
        const py::ssize_t S = z.shape(1);
        py::array_t<double> out({B, S, (py::ssize_t)s.n()});
        double* o = out.mutable_data();
        py::gil_scoped_release release;
        s.model_seeds(Tc.data(), z.data(), B, S, o);
        return out;
      }, py::arg("Tc"), py::arg("z"),
         "The prior's canonical seeds (B,S,n) for canonical targets Tc (B,4,4) and noise z (B,S,n_max) float32.")
      .def("to_canonical", [](const Solver& s, const Arr& T) {
        require_shape(T, {{kAny, "B"}, 4, 4}, "T");
        py::array_t<double> out({T.shape(0), (py::ssize_t)4, (py::ssize_t)4});
        s.to_canonical(T.data(), (long)T.shape(0), out.mutable_data());
        return out;
      }, py::arg("T"), "Targets (B,4,4) in the base frame -> the canonical frame (InvalidTarget if not rigid).")
      .def_property_readonly("n", &Solver::n)
      .def_property_readonly("nq", &Solver::nq)
      .def_property_readonly("n_max", &Solver::n_max)
      .def_property_readonly("scale", &Solver::scale)
      .def_property_readonly("isa", [](const Solver& s) { return std::string(s.isa()); })
      .def_property_readonly("canonical", [](const Solver& s) {
        const Chain& c = s.canonical();
        const py::ssize_t n = c.n;
        auto vec = [](const double* d, std::vector<py::ssize_t> shape) {
          py::array_t<double> a(shape);
          std::copy(d, d + a.size(), a.mutable_data());
          return a;
        };
        py::dict out;
        out["w"] = vec(c.w.data(), {n, 3});
        out["p"] = vec(c.p.data(), {n, 3});
        out["lower"] = vec(c.lower.data(), {n});
        out["upper"] = vec(c.upper.data(), {n});
        out["M"] = vec(c.M.data(), {4, 4});
        out["base"] = vec(s.base(), {4, 4});
        out["flips"] = vec(s.flips(), {n});
        out["offsets"] = vec(s.offsets(), {n});
        out["scale"] = s.scale();
        return out;
      }, "The canonical chain and its maps: dict(w, p, lower, upper, M, base, flips, offsets, scale).");
}
