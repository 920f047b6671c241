// A Cartesian controller on morphik: the tool tracks a circle (radius 5 cm, in the plane of the base's x and y axes,
// around its starting pose, orientation held) at 1 kHz for one revolution per second; each solve is warm-started
// from the last q. Prints the timing of the solves and how many converged, judged by Pinocchio's FK.
//
//   controller <robot.urdf> <tip frame> [base frame] [steps]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <morphik/solver.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/parsers/urdf.hpp>

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s <robot.urdf> <tip frame> [base frame] [steps]\n", argv[0]);
    return 2;
  }
  const std::string tip = argv[2], base = argc > 3 ? argv[3] : "";
  const int steps = argc > 4 ? std::stoi(argv[4]) : 1000;
  try {
    pinocchio::Model model;
    pinocchio::urdf::buildModel(argv[1], model);
    pinocchio::Data data(model);
    morphik::Solver solver(model, tip, base);  // the shipped prior, default options

    const auto base_id = base.empty() ? pinocchio::FrameIndex(0) : model.getFrameId(base);
    auto tip_pose = [&](const Eigen::VectorXd& q) {
      pinocchio::framesForwardKinematics(model, data, q);
      return data.oMf[base_id].actInv(data.oMf[model.getFrameId(tip)]);
    };
    // start from the middle of the limits, reached by a first solve
    Eigen::VectorXd q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit);
    const pinocchio::SE3 start = tip_pose(q);
    morphik::IKResult r = solver.solve(start);
    q = r.q;

    std::vector<double> us;
    us.reserve(steps);
    int converged = 0;
    double worst = 0.0;
    const double radius = 0.05;
    for (int k = 1; k <= steps; ++k) {
      const double a = 2.0 * M_PI * k / steps;
      pinocchio::SE3 target = start;
      target.translation() += Eigen::Vector3d(radius * (std::cos(a) - 1.0), radius * std::sin(a), 0.0);
      const auto t0 = std::chrono::steady_clock::now();
      solver.solve(target, q, r);  // warm start from the last answer; reuses r's storage (no allocation)
      const auto t1 = std::chrono::steady_clock::now();
      us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
      const double err = (tip_pose(r.q).translation() - target.translation()).norm();
      worst = std::max(worst, err);
      converged += r.converged && err < 1e-3;
      q = r.q;
    }
    std::sort(us.begin(), us.end());
    std::printf("%s: %d joints, %d steps of a %.0f mm circle\n", model.name.c_str(), solver.n(), steps, 1e3 * radius);
    std::printf("converged %d/%d (worst position error %.2e m, by Pinocchio)\n", converged, steps, worst);
    std::printf("solve time: median %.1f us, p90 %.1f us, p99 %.1f us, max %.1f us\n", us[us.size() / 2],
                us[us.size() * 9 / 10], us[us.size() * 99 / 100], us.back());
    return converged == steps ? 0 : 1;
  } catch (const morphik::Error& e) {  // UnknownFrame, UnsupportedJoint, InvalidChain, ...
    std::fprintf(stderr, "morphik: %s\n", e.what());
    return 2;
  }
}
