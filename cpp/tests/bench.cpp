// The C++ benchmark: single-target solves with model seeds and with uniform seeds, and tracking (Gaussian steps of
// 0.02 rad per joint, q_init the last answer), each judged by Pinocchio's FK at 1 mm / 1 degree within the limits.
// scripts/bench_cpp.py writes the targets (configurations per robot), runs this and the Python and TRAC-IK rows,
// and prints the table (results/cpp.md).
//
//   morphik_bench <targets file> [track steps]
//   targets file: per robot a line "robot <name> <urdf> <base> <tip> <count>", then <count> lines of nq numbers
//   prints per robot: "result <name> <n> <model median us> <model solved> <uniform median us> <uniform solved>
//                      <count> <track median us> <track solved> <track steps>"
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <morphik/solver.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/parsers/urdf.hpp>

namespace {

struct Judge {
  const pinocchio::Model& model;
  pinocchio::Data data;
  pinocchio::FrameIndex base, tip;
  Judge(const pinocchio::Model& m, const std::string& b, const std::string& t)
      : model(m), data(m), base(b.empty() ? 0 : m.getFrameId(b)), tip(m.getFrameId(t)) {}
  pinocchio::SE3 pose(const Eigen::VectorXd& q) {
    pinocchio::framesForwardKinematics(model, data, q);
    return data.oMf[base].actInv(data.oMf[tip]);
  }
  // within 1 mm / 1 degree, and the chain's bounded joints within their limits (joints off the chain stay at
  // q_init or neutral, which may lie outside theirs: a gripper's fingers)
  bool solves(const Eigen::VectorXd& q, const pinocchio::SE3& target, const morphik::JointMap& map) {
    const pinocchio::SE3 got = pose(q);
    const double ep = (got.translation() - target.translation()).norm();
    const double eo = pinocchio::log3(got.rotation().transpose() * target.rotation()).norm();
    bool inside = true;
    for (size_t i = 0; i < map.idx_q.size(); ++i) {
      const int k = map.idx_q[i];
      if (!map.continuous[i])
        inside = inside && q[k] >= model.lowerPositionLimit[k] - 1e-6 && q[k] <= model.upperPositionLimit[k] + 1e-6;
    }
    return ep < 1e-3 && eo < 0.017453292519943295 && inside;
  }
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

template <class F>
double time_us(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s <targets file> [track steps]\n", argv[0]);
    return 2;
  }
  const int track_steps = argc > 2 ? std::stoi(argv[2]) : 200;
  std::ifstream in(argv[1]);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream h(line);
    std::string tag, name, urdf, base, tip;
    int count = 0;
    h >> tag >> name >> urdf >> base >> tip >> count;
    if (tag != "robot") continue;
    if (base == "-") base.clear();
    pinocchio::Model model;
    pinocchio::urdf::buildModel(urdf, model);
    std::vector<Eigen::VectorXd> qs;
    for (int k = 0; k < count && std::getline(in, line); ++k) {
      std::istringstream v(line);
      Eigen::VectorXd q(model.nq);
      for (int i = 0; i < model.nq; ++i) v >> q[i];
      qs.push_back(q);
    }
    Judge judge(model, base, tip);
    std::vector<pinocchio::SE3> targets;
    for (const auto& q : qs) targets.push_back(judge.pose(q));
    morphik::SolverOptions uni;
    uni.seeds = morphik::SeedSource::Uniform;
    morphik::Solver model_solver(model, tip, base), uniform_solver(model, tip, base, uni);
    double res[2][2];
    morphik::Solver* solvers[2] = {&model_solver, &uniform_solver};
    for (int s = 0; s < 2; ++s) {
      morphik::IKResult r;
      for (int k = 0; k < 5; ++k) solvers[s]->solve(targets[k % targets.size()]);  // warm-up
      std::vector<double> us;
      int solved = 0;
      for (size_t k = 0; k < targets.size(); ++k) {
        us.push_back(time_us([&] { r = solvers[s]->solve(targets[k]); }));
        solved += judge.solves(r.q, targets[k], solvers[s]->chain().map);
      }
      res[s][0] = median(us);
      res[s][1] = solved;
    }
    // tracking: Gaussian steps of 0.02 rad per chain joint from the first configuration, q_init the last answer
    const morphik::JointMap& map = model_solver.chain().map;
    const morphik::Chain& chain = model_solver.chain().chain;
    std::mt19937 gen(1);
    std::normal_distribution<double> step(0.0, 0.02);
    Eigen::VectorXd angles(chain.n), q_target(model.nq);
    map.from_q(qs[0].data(), angles.data());
    morphik::IKResult r = model_solver.solve(targets[0]);
    std::vector<double> track_us;
    int tracked = 0;
    for (int k = 0; k < track_steps; ++k) {
      for (int i = 0; i < chain.n; ++i)
        angles[i] = std::min(chain.upper[i], std::max(chain.lower[i], angles[i] + step(gen)));
      map.to_q(angles.data(), q_target.data());
      const pinocchio::SE3 target = judge.pose(q_target);
      const Eigen::VectorXd q_init = r.q;
      track_us.push_back(time_us([&] { model_solver.solve(target, q_init, r); }));
      tracked += judge.solves(r.q, target, map);
    }
    std::printf("result %s %d %.2f %d %.2f %d %d %.2f %d %d\n", name.c_str(), chain.n, res[0][0], (int)res[0][1],
                res[1][0], (int)res[1][1], count, median(track_us), tracked, track_steps);
    std::fflush(stdout);
  }
  return 0;
}
