// morphik::Solver on imported chains, without Pinocchio: the bad-input battery, the Python pipeline reproduced
// exactly from the same noise and restart stream (parity fixtures), no heap allocation on the tracking path, and
// threads = 1 starting no thread.
#include <doctest/doctest.h>

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <new>
#include <random>
#include <string>

#include "fixtures.hpp"
#include "morphik/chain_solver.hpp"
#include "morphik/dls.hpp"
#include "morphik/kinematics.hpp"
#include "morphik/onestep.hpp"
#include "morphik/symmetry.hpp"
#include "morphik/weights.hpp"

using namespace morphik;

// Counting operator new: `g_counting` on, every allocation of this process is counted (malloc/free underneath,
// so GCC's -Wmismatched-new-delete on the replacement itself is a false alarm).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
static std::atomic<long> g_allocations{0};
static std::atomic<bool> g_counting{false};
// The whole replaceable family (plain, array, nothrow, aligned), so that every allocation is counted and every
// pointer is freed by the allocator that made it (sanitizers check the pairs).
static void* counted(std::size_t n, std::size_t align) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (n == 0) n = 1;
  if (align <= alignof(std::max_align_t)) return std::malloc(n);
  return std::aligned_alloc(align, (n + align - 1) / align * align);
}
static void* or_throw(void* p) {
  if (!p) throw std::bad_alloc();
  return p;
}
void* operator new(std::size_t n) { return or_throw(counted(n, 0)); }
void* operator new[](std::size_t n) { return or_throw(counted(n, 0)); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept { return counted(n, 0); }
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept { return counted(n, 0); }
void* operator new(std::size_t n, std::align_val_t a) { return or_throw(counted(n, (std::size_t)a)); }
void* operator new[](std::size_t n, std::align_val_t a) { return or_throw(counted(n, (std::size_t)a)); }
void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept { return counted(n, (std::size_t)a); }
void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept { return counted(n, (std::size_t)a); }
// malloc too, where no sanitizer owns it: Eigen's aligned allocations go there, not through operator new.
static std::atomic<long> g_mallocs{0};
#if defined(__has_feature)  // clang names its sanitizers this way, GCC by __SANITIZE_ADDRESS__
#if __has_feature(address_sanitizer) || __has_feature(memory_sanitizer) || __has_feature(thread_sanitizer)
#define MORPHIK_SANITIZED_MALLOC 1
#endif
#endif
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__) && !defined(MORPHIK_SANITIZED_MALLOC) && \
    defined(__GLIBC__)
#define MORPHIK_COUNTS_MALLOC 1
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void* malloc(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(n);
}
void* calloc(std::size_t k, std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(k, n);
}
void* realloc(void* p, std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  *out = __libc_memalign(a, n);
  return *out ? 0 : 12;  // ENOMEM
}
}
#endif
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }

namespace {

// A UR5-like 6-DoF arm (z, y, y, y, z, y axes), limits +-2 pi, nq = 6 (joint i at q[i]).
ImportedChain ur_like(int n = 6) {
  ImportedChain ic;
  const double axes[9][3] = {{0, 0, 1}, {0, 1, 0}, {0, 1, 0}, {0, 1, 0}, {0, 0, 1}, {0, 1, 0}, {0, 0, 1}, {0, 1, 0}, {1, 0, 0}};
  const double pts[9][3] = {{0, 0, 0.089}, {0, 0.136, 0.089}, {0.425, 0.016, 0.089}, {0.817, 0.016, 0.089},
                            {0.817, 0.109, 0.089}, {0.817, 0.109, -0.006}, {0.817, 0.2, -0.006}, {0.9, 0.2, -0.006},
                            {0.95, 0.2, -0.006}};
  ic.chain.n = n;
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      ic.chain.w.push_back(axes[i][k]);
      ic.chain.p.push_back(pts[i][k]);
    }
    ic.chain.lower.push_back(-2 * kPi);
    ic.chain.upper.push_back(2 * kPi);
    ic.map.idx_q.push_back(i);
    ic.map.continuous.push_back(0);
    ic.map.joint_names.push_back("j" + std::to_string(i));
  }
  const double M[16] = {1, 0, 0, 1.0, 0, 1, 0, 0.3, 0, 0, 1, -0.006, 0, 0, 0, 1};
  std::copy(M, M + 16, ic.chain.M.begin());
  ic.map.nq = n;
  ic.map.q_ref = Eigen::VectorXd::Zero(n);
  ic.name = "ur_like";
  ic.base = "base";
  ic.tip = "tool";
  return ic;
}

Eigen::Matrix4d fk_of(const ImportedChain& ic, const Eigen::VectorXd& q) {
  double T[16];
  pose_to(fk(ic.chain.view(), q.data()), T);
  Eigen::Matrix4d out;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out(r, c) = T[4 * r + c];
  return out;
}

template <class E, class F>
void throws_one_line(F&& f) {
  bool thrown = false;
  try {
    f();
  } catch (const E& e) {
    thrown = true;
    const Error* base = &e;  // every one is a morphik::Error and a std::runtime_error
    const std::runtime_error* rt = &e;
    CHECK(base != nullptr);
    CHECK(rt != nullptr);
    CHECK(std::string(e.what()).find('\n') == std::string::npos);
    CHECK(!std::string(e.what()).empty());
  }
  CHECK(thrown);
}

int thread_count() {
  std::ifstream f("/proc/self/status");
  std::string key;
  while (f >> key)
    if (key == "Threads:") {
      int n;
      f >> n;
      return n;
    }
  return -1;
}

}  // namespace

TEST_CASE("bad chains raise InvalidChain") {
  SolverOptions o;
  o.seeds = SeedSource::Uniform;
  throws_one_line<InvalidChain>([&] { Solver s(ur_like(5), o); });  // too few joints for the model
  {
    ImportedChain ic = ur_like(9);
    ic.chain.n = 0;
    throws_one_line<InvalidChain>([&] { Solver s(ic, o); });
  }
  ImportedChain nan = ur_like();
  nan.chain.p[4] = NAN;
  throws_one_line<InvalidChain>([&] { Solver s(nan, o); });
  ImportedChain zero = ur_like();
  zero.chain.w[3] = zero.chain.w[4] = zero.chain.w[5] = 0.0;
  throws_one_line<InvalidChain>([&] { Solver s(zero, o); });
  ImportedChain limits = ur_like();
  limits.chain.lower[2] = 1.0;
  limits.chain.upper[2] = 0.0;
  throws_one_line<InvalidChain>([&] { Solver s(limits, o); });
  ImportedChain sizes = ur_like();
  sizes.chain.p.pop_back();
  throws_one_line<InvalidArgument>([&] { Solver s(sizes, o); });
  ImportedChain map = ur_like();
  map.map.idx_q[5] = 6;
  throws_one_line<InvalidArgument>([&] { Solver s(map, o); });
}

TEST_CASE("bad options raise InvalidArgument; a missing weights file CheckpointError") {
  auto with = [](auto set) {
    SolverOptions o;
    o.seeds = SeedSource::Uniform;
    set(o);
    return o;
  };
  throws_one_line<InvalidArgument>([&] { Solver s(ur_like(), with([](SolverOptions& o) { o.samples = -1; })); });
  throws_one_line<InvalidArgument>([&] { Solver s(ur_like(), with([](SolverOptions& o) { o.position_weight = -1; })); });
  throws_one_line<InvalidArgument>([&] {
    Solver s(ur_like(), with([](SolverOptions& o) { o.position_weight = o.orientation_weight = 0; }));
  });
  throws_one_line<InvalidArgument>([&] { Solver s(ur_like(), with([](SolverOptions& o) { o.position_tolerance = 0; })); });
  throws_one_line<InvalidArgument>([&] { Solver s(ur_like(), with([](SolverOptions& o) { o.damping = NAN; })); });
  throws_one_line<InvalidArgument>([&] { Solver s(ur_like(), with([](SolverOptions& o) { o.restarts = -1; })); });
  throws_one_line<InvalidArgument>([&] { Solver s(ur_like(), with([](SolverOptions& o) { o.isa = "avx9000"; o.seeds = SeedSource::Model; })); });
  SolverOptions o;
  o.weights = "/nonexistent/prior.safetensors";
  throws_one_line<CheckpointError>([&] { Solver s(ur_like(), o); });
}

TEST_CASE("bad targets raise InvalidTarget; a bad q_init InvalidArgument; outside the limits is clamped") {
  SolverOptions o;
  o.seed = 3;
  Solver s(ur_like(), o);
  const ImportedChain ic = ur_like();
  Eigen::VectorXd q(6);
  q << 0.3, -0.8, 1.1, -0.4, 0.7, 0.2;
  const Eigen::Matrix4d T = fk_of(ic, q);
  Eigen::Matrix4d bad = T;
  bad(0, 3) = NAN;
  throws_one_line<InvalidTarget>([&] { s.solve(bad); });
  bad = T;
  bad(1, 1) = INFINITY;
  throws_one_line<InvalidTarget>([&] { s.solve(bad); });
  bad = T;
  bad(3, 0) = 0.5;
  throws_one_line<InvalidTarget>([&] { s.solve(bad); });
  bad = T;
  bad.block<3, 3>(0, 0) *= 2.0;
  throws_one_line<InvalidTarget>([&] { s.solve(bad); });
  throws_one_line<InvalidTarget>([&] { s.sample(bad, 8); });
  throws_one_line<InvalidArgument>([&] { s.sample(T, 0); });
  throws_one_line<InvalidArgument>([&] { s.solve(T, Eigen::VectorXd::Zero(5)); });
  throws_one_line<InvalidArgument>([&] { s.solve(T, Eigen::VectorXd::Zero(7)); });
  Eigen::VectorXd qn = q;
  qn[2] = NAN;
  throws_one_line<InvalidArgument>([&] { s.solve(T, qn); });
  // a q_init outside the limits is accepted and clamped: the answer lies within them and solves the target
  Eigen::VectorXd far = q;
  far[0] = 9.0;  // beyond +2 pi
  const IKResult r = s.solve(T, far);
  CHECK(r.converged);
  for (int i = 0; i < 6; ++i) {
    CHECK(r.q[i] >= ic.chain.lower[i]);
    CHECK(r.q[i] <= ic.chain.upper[i]);
  }
  // the solver still works after every error
  const IKResult ok = s.solve(T);
  CHECK(ok.converged);
  CHECK(ok.position_error < 1e-3);
}

TEST_CASE("solve, tracking and sample on a chain (model seeds), judged by the chain's own FK") {
  SolverOptions o;
  o.seed = 11;
  Solver s(ur_like(), o);
  const ImportedChain ic = ur_like();
  std::srand(5);
  int solved = 0;
  for (int k = 0; k < 16; ++k) {
    Eigen::VectorXd q(6);
    for (int i = 0; i < 6; ++i) q[i] = -3.0 + 6.0 * std::rand() / (double)RAND_MAX;
    const Eigen::Matrix4d T = fk_of(ic, q);
    const IKResult r = s.solve(T);
    const Eigen::Matrix4d got = fk_of(ic, r.q);
    const double ep = (got.block<3, 1>(0, 3) - T.block<3, 1>(0, 3)).norm();
    CHECK(std::abs(ep - r.position_error) < 1e-9);
    solved += r.converged && ep < 1e-3;
  }
  CHECK(solved == 16);
  Eigen::VectorXd q(6);
  q << 0.3, -0.8, 1.1, -0.4, 0.7, 0.2;
  const Eigen::Matrix4d T = fk_of(ic, q);
  const IKResult same = s.solve(T, q);  // in spec as given: returned bit for bit
  CHECK(same.q == q);
  const std::vector<IKResult> samples = s.sample(T, 64);
  CHECK(samples.size() == 64);
  int conv = 0;
  for (const IKResult& r : samples) {
    if (!r.converged) continue;
    ++conv;
    CHECK((fk_of(ic, r.q).block<3, 1>(0, 3) - T.block<3, 1>(0, 3)).norm() < 1e-3);
  }
  CHECK(conv >= 16);
  int conv_turns = 0;  // turns = true: also over whole turns (Python's sample(turns=True)); still every one exact
  for (const IKResult& r : s.sample(T, 64, true)) {
    if (!r.converged) continue;
    ++conv_turns;
    CHECK((fk_of(ic, r.q).block<3, 1>(0, 3) - T.block<3, 1>(0, 3)).norm() < 1e-3);
    for (int i = 0; i < 6; ++i) CHECK(std::abs(r.q[i]) <= 2 * kPi + 1e-12);
  }
  CHECK(conv_turns >= 16);
}

TEST_CASE("model seeds stay honest: with polish_steps = 0 the candidates are the network's seeds, bit for bit") {
  Solver s(ur_like(), SolverOptions{});
  REQUIRE(s.has_network());
  const ImportedChain ic = ur_like();
  Eigen::VectorXd q(6);
  q << 0.3, -0.8, 1.1, -0.4, 0.7, 0.2;
  const Eigen::Matrix4d T = fk_of(ic, q);
  double Tr[16], Tc[16];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) Tr[4 * r + c] = T(r, c);
  s.to_canonical(Tr, 1, Tc);
  const int S = 16, n = s.n();
  std::mt19937 gen(11);
  std::normal_distribution<float> normal;
  std::vector<float> z((size_t)S * s.n_max());
  for (auto& v : z) v = normal(gen);
  std::vector<double> seeds((size_t)S * n);
  s.model_seeds(Tc, z.data(), 1, S, seeds.data());
  BatchRequest r;
  r.B = 1;
  r.targets = Tr;
  r.S = S;
  r.noise = z.data();
  r.polish_steps = 0;
  BatchResult out;
  s.solve_batch(r, out);
  REQUIRE(out.theta.size() == seeds.size());
  CHECK(out.theta == seeds);  // no DLS step, no restart, no refinement touched a seed
  int moved = 0;  // and a polished solve does move them: the comparison above can fail
  r.polish_steps = 3;
  s.solve_batch(r, out);
  for (size_t i = 0; i < seeds.size(); ++i) moved += out.theta[i] != seeds[i];
  CHECK(moved > 0);
}

TEST_CASE("seeds drawn in the library (BatchRequest::draw): reproducible, each target's own, either source") {
  const ImportedChain ic = ur_like();
  std::srand(21);
  std::vector<double> T(16 * 3);
  for (int b = 0; b < 3; ++b) {
    Eigen::VectorXd q(6);
    for (int i = 0; i < 6; ++i) q[i] = -2.0 + 4.0 * std::rand() / (double)RAND_MAX;
    const Eigen::Matrix4d M = fk_of(ic, q);
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) T[16 * b + 4 * r + c] = M(r, c);
  }
  for (SeedSource src : {SeedSource::Model, SeedSource::Uniform}) {
    SolverOptions o;
    o.seeds = src;
    Solver s(ur_like(), o);
    BatchRequest r;
    r.targets = T.data();
    r.S = 8;
    r.draw = true;
    r.stream = 12345;
    BatchResult three, two, again, other;
    r.B = 3;
    s.solve_batch(r, three);
    s.solve_batch(r, again);
    CHECK(three.theta == again.theta);  // the same stream, the same draws and results
    CHECK(three.q == again.q);
    r.B = 2;
    s.solve_batch(r, two);  // target b's draws do not depend on the batch around it
    CHECK(std::equal(two.theta.begin(), two.theta.end(), three.theta.begin()));
    r.B = 3;
    r.stream = 54321;
    s.solve_batch(r, other);
    CHECK(other.theta != three.theta);
    for (int b = 0; b < 3; ++b) CHECK(three.converged[b]);
    std::vector<float> z(8 * (size_t)std::max(1, s.n_max()));
    r.noise = z.data();  // draw and noise together: refused
    CHECK_THROWS_AS(s.solve_batch(r, other), InvalidArgument);
  }
}

TEST_CASE("a veto (BatchRequest::admissible): refusing a region sends its candidates to the rescue") {
  const ImportedChain ic = ur_like();
  Eigen::VectorXd q0(6);
  q0 << 0.4, -1.1, 1.3, 0.2, 0.9, -0.5;
  const Eigen::Matrix4d M = fk_of(ic, q0);
  double T[16];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T[4 * r + c] = M(r, c);
  SolverOptions o;
  o.seeds = SeedSource::Uniform;
  Solver s(ur_like(), o);
  BatchRequest r;
  r.B = 1;
  r.targets = T;
  r.S = 8;
  r.draw = true;
  r.stream = 99;
  BatchResult plain, all, none, half;
  s.solve_batch(r, plain);
  struct Count {
    int asked = 0;
    bool (*rule)(const double*) = nullptr;
  } count;
  auto veto = [](void* ctx, const double* q) {
    auto* c = static_cast<Count*>(ctx);
    ++c->asked;
    return c->rule(q);
  };
  r.admissible = veto;
  r.admissible_context = &count;
  count.rule = [](const double*) { return true; };
  s.solve_batch(r, all);  // a veto that accepts everything changes nothing
  CHECK(count.asked > 0);
  CHECK(all.q == plain.q);
  CHECK(all.theta == plain.theta);
  count.rule = [](const double*) { return false; };
  s.solve_batch(r, none);  // one that refuses everything: nothing converged, the best effort returned
  CHECK_FALSE(none.converged[0]);
  for (unsigned char k : none.cand_converged) CHECK_FALSE(k);
  // refusing the half-space of the answer's first joint: the answer comes from the other half, in spec
  static double first;
  first = plain.q[0];
  count.rule = [](const double* q) { return (q[0] - first) * (q[0] - first) > 0.25; };
  s.solve_batch(r, half);
  CHECK(half.converged[0]);
  CHECK(std::abs(half.q[0] - first) > 0.5);
  CHECK(half.position_error[0] < o.position_tolerance);
  for (size_t i = 0; i < half.cand_converged.size(); ++i)
    if (half.cand_converged[i]) CHECK(std::abs(half.theta[i * 6] * s.flips()[0] + s.offsets()[0] - first) > 0.5);
}

TEST_CASE("the allocation counters see an allocation") {
  g_allocations = 0;
  g_mallocs = 0;
  g_counting = true;
  auto* v = new std::vector<double>(100);
  void* volatile p = std::malloc(64);
  g_counting = false;
  std::free(p);
  delete v;
  CHECK(g_allocations.load() >= 2);
#if defined(MORPHIK_COUNTS_MALLOC)
  CHECK(g_mallocs.load() >= 1);
#endif
}

TEST_CASE("no heap allocation on the tracking path; threads = 1 starts no thread") {
  SolverOptions o;
  o.seed = 2;
  Solver s(ur_like(), o);
  const ImportedChain ic = ur_like();
  Eigen::VectorXd q(6), q_init(6);
  q << 0.3, -0.8, 1.1, -0.4, 0.7, 0.2;
  IKResult r = s.solve(fk_of(ic, q));  // sizes the result
  const int threads = thread_count();
  std::srand(9);
  long allocations = 0;
  int converged = 0;
  g_mallocs = 0;
  for (int k = 0; k < 200; ++k) {  // Gaussian-ish steps of about 0.02 rad per joint, q_init the last answer
    q_init = r.q;
    for (int i = 0; i < 6; ++i) {
      double g = 0.0;
      for (int j = 0; j < 12; ++j) g += std::rand() / (double)RAND_MAX;
      q[i] += 0.02 * (g - 6.0);
    }
    const Eigen::Matrix4d T = fk_of(ic, q);
    g_allocations = 0;
    g_counting = true;
    s.solve(T, q_init, r);
    g_counting = false;
    allocations += g_allocations;
    converged += r.converged;
  }
  CHECK(allocations == 0);
  CHECK(g_mallocs.load() == 0);
  CHECK(converged == 200);
  s.sample(fk_of(ic, q), 256);  // threads = 1 (the default): sample's batch runs on the caller
  CHECK(thread_count() == threads);
}

TEST_CASE("no heap allocation on a whole solve once warm (model seeds, no q_init or a q_init far away)") {
  SolverOptions o;
  o.seed = 4;
  Solver s(ur_like(), o);
  const ImportedChain ic = ur_like();
  std::srand(5);
  auto random_q = [&] {
    Eigen::VectorXd q(6);
    for (int i = 0; i < 6; ++i) q[i] = -2.5 + 5.0 * std::rand() / (double)RAND_MAX;
    return q;
  };
  IKResult r;
  for (int k = 0; k < 20; ++k) s.solve(fk_of(ic, random_q()), r);  // warm: the scratch buffers reach their sizes
  long allocations = 0;
  int converged = 0;
  g_mallocs = 0;
  for (int k = 0; k < 100; ++k) {
    const Eigen::Matrix4d T = fk_of(ic, random_q());
    const Eigen::VectorXd far = random_q();
    g_allocations = 0;
    g_counting = true;
    if (k % 2) s.solve(T, r);
    else s.solve(T, far, r);
    g_counting = false;
    allocations += g_allocations;
    converged += r.converged;
  }
  MESSAGE("operator new calls in 100 solves: " << allocations << ", malloc calls: " << g_mallocs.load());
  CHECK(allocations == 0);
  CHECK(g_mallocs.load() == 0);  // always 0 where malloc is not counted (sanitizer builds)
  CHECK(converged >= 99);
}

TEST_CASE("the Python pipeline, reproduced exactly from its stream (fixtures): the same draws, the same result") {
  for (const char* robot : {"panda", "ur5", "xarm7"}) {
    if (!fixtures::available(robot)) {
      MESSAGE("parity fixtures not written (MORPHIK_CPP_FIXTURES); skipped");
      return;
    }
    CAPTURE(std::string(robot));
    const fixtures::Fixture f = fixtures::load(robot);
    SolverOptions o;
    o.threads = 0;
    o.int8 = false;  // as the fixtures' Python solves (tests/test_cpp_fixtures.py)
    // the forward pass's instruction set of the Python run: the same kernels give the same bits; a build without
    // them (the sanitizer build compiles the generic ones only) is held to rounding instead
    const auto isas = OneStepForward::available_isas();
    const bool exact = std::find(isas.begin(), isas.end(), f.s("isa")) != isas.end();
    if (exact) o.isa = f.s("isa");
    const ImportedChain chain = fixtures::chain_of(f);
    Solver s(chain, o, load_weights(f.s("weights")));
    const int nq = s.nq();
    const int n_joints = chain.chain.n;
    const auto& T = f.a("targets");
    auto run = [&](const std::string& key, long b, const double* q_init) {
      BatchRequest r;
      r.B = 1;
      r.targets = T.v.data() + 16 * b;
      r.S = (int)f.a(key + "_samples").v[0];
      r.draw = true;  // the noise drawn here from the stream, as in the Python solve
      r.q_init = q_init;
      r.q_init_rows = q_init ? 1 : 0;
      r.polish_steps = (int)f.a(key + "_polish_steps").v[0];  // the Python solve's default
      r.stream = std::stoull(f.s(key + "_stream"));
      BatchResult out;
      s.solve_batch(r, out);
      const auto& q = f.a(key + "_q").v;
      double diff = 0.0;
      for (int i = 0; i < nq; ++i) diff = std::max(diff, std::abs(out.q[i] - q[i]));
      const double dep = std::abs(out.position_error[0] - f.a(key + "_ep").v[0]);
      const double deo = std::abs(out.orientation_error[0] - f.a(key + "_eo").v[0]);
      if (exact) {
        CHECK(diff == 0.0);
        CHECK(dep == 0.0);
        CHECK(deo == 0.0);
      } else {
        // seeds 1e-7 apart (other kernels): a 6-joint arm lands on the same solution; a redundant arm's may slide
        // along its self-motion (by ~1e-6, and by a few 1e-3 rad where the active set freezes a joint at its limit
        // in one run and not the other: a discrete decision), so there both must be exact solutions of the target
        if (n_joints == 6) CHECK(diff < 1e-4);
        else if (diff >= 1e-4) MESSAGE("slid along the self-motion by " << diff << " rad");
        CHECK(dep < 1e-9);
        CHECK(deo < 1e-9);
      }
      return out;
    };
    for (long k = 0; k < T.shape[0]; ++k) {
      const BatchResult out = run("solve" + std::to_string(k), k, nullptr);
      CHECK((bool)out.converged[0] == (f.a("solve" + std::to_string(k) + "_ok").v[0] != 0.0));
    }
    for (long k = 0; k < 2; ++k) {
      const std::string key = "track" + std::to_string(k);
      const BatchResult out = run(key, k, f.a(key + "_q_init").v.data());
      CHECK(out.shortcut == (f.a(key + "_shortcut").v[0] != 0.0));
    }
  }
}

TEST_CASE("flip_triples finds a spherical wrist bent off its parallel pose, and its flip keeps the tool pose") {
  // a 6-joint arm: z shoulder, y, y elbow, then a z-y-z' wrist through one point whose last axis is the z axis
  // turned by 0.7 rad about the wrist's y axis: parallel outer axes only at a middle angle of -0.7
  const double beta = 0.7;
  Chain c;
  c.n = 6;
  c.w = {0, 0, 1, 0, 1, 0, 0, 1, 0, 0, 0, 1, 0, 1, 0, std::sin(beta), 0, std::cos(beta)};
  c.p = {0, 0, 0, 0, 0, 0.3, 0.4, 0, 0.3, 0.4, 0, 0.7, 0.4, 0, 0.7, 0.4, 0, 0.7};
  c.M = {1, 0, 0, 0.5, 0, 1, 0, 0.1, 0, 0, 1, 0.9, 0, 0, 0, 1};
  c.lower.assign(6, -kPi);
  c.upper.assign(6, kPi);
  const std::vector<Flip> flips = flip_triples(c);
  REQUIRE(flips.size() == 1);
  CHECK(flips[0].first == 3);
  CHECK(std::abs(std::remainder(flips[0].mirror + 2 * beta, kTwoPi)) < 1e-12);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  for (int k = 0; k < 20; ++k) {
    double q[6], f[6];
    for (int j = 0; j < 6; ++j) q[j] = f[j] = u(rng);
    f[3] += kPi;
    f[4] = flips[0].mirror - q[4];
    f[5] += kPi;
    const Pose a = fk(c.view(), q), b = fk(c.view(), f);
    CHECK((a.t - b.t).norm() < 1e-12);
    CHECK((a.R - b.R).norm() < 1e-12);
  }
}

TEST_CASE("the active set: where a joint sits at its limit in the solution, DLS converges where the clamped step stalls") {
  // a 7-joint arm with +-2 rad limits; goals with one joint exactly at a limit, starts 0.15 rad away in the others
  // with that joint at its limit too; 10 steps each way, judged by the chain's own FK (Python judges by Pinocchio)
  ImportedChain ic = ur_like(7);
  for (int i = 0; i < 7; ++i) ic.chain.lower[i] = -2.0, ic.chain.upper[i] = 2.0;
  const ChainView c = ic.chain.view();
  std::mt19937_64 gen(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const int count = 64;
  int reached[2] = {0, 0};
  for (int k = 0; k < count; ++k) {
    double goal[7], start[7];
    for (int i = 0; i < 7; ++i) goal[i] = 1.8 * u(gen);
    const int j = k % 7;
    goal[j] = (k / 7) % 2 ? ic.chain.upper[j] : ic.chain.lower[j];
    for (int i = 0; i < 7; ++i) start[i] = std::min(2.0, std::max(-2.0, goal[i] + 0.15 * u(gen)));
    start[j] = goal[j];
    const Pose target = fk(c, goal);
    for (int active = 0; active < 2; ++active) {
      DLSOptions o;
      o.steps = 10;
      o.active_set = active == 1;
      double q[7], pe[11], re[11];
      std::copy(start, start + 7, q);
      dls(c, ic.chain.lower.data(), ic.chain.upper.data(), q, target, o, pe, re);
      for (int i = 0; i < 7; ++i) REQUIRE((q[i] >= -2.0 && q[i] <= 2.0));  // within the limits exactly
      reached[active] += pe[10] < 1e-9 && re[10] < 1e-9;
    }
  }
  MESSAGE("reached: clamped " << reached[0] << ", active set " << reached[1] << " of " << count);
  CHECK(reached[1] >= 0.85 * count);
  CHECK(reached[1] >= reached[0] + count / 4);
}
