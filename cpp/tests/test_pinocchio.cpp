// The header-only Pinocchio import and end-to-end solves: the C++ import gives the Python import's chain and
// canonical form (fixtures, 1e-12); Panda, UR5 and xArm7 from example-robot-data solve >= 99% of FK targets at
// 1 mm / 1 degree judged by Pinocchio's own FK; bad input throws morphik::Error subclasses.
#include <doctest/doctest.h>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/parsers/urdf.hpp>
#include <random>
#include <string>

#include "fixtures.hpp"
#include "morphik/solver.hpp"

namespace {

struct Robot {
  const char* name;
  const char* urdf;  // under example-robot-data's robots folder
  const char* base;
  const char* tip;
};
const Robot kRobots[] = {
    {"panda", "panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp"},
    {"ur5", "ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"},
    {"xarm7", "xarm_description/urdf/xarm7.urdf", "link_base", "link_eef"},
};

pinocchio::Model load(const Robot& r) {
  pinocchio::Model m;
  pinocchio::urdf::buildModel(std::string(EXAMPLE_ROBOT_DATA_MODEL_DIR) + "/" + r.urdf, m);
  return m;
}

// The tip pose in the base frame at q, by Pinocchio.
pinocchio::SE3 tip_pose(const pinocchio::Model& m, pinocchio::Data& d, const Eigen::VectorXd& q, const Robot& r) {
  pinocchio::framesForwardKinematics(m, d, q);
  return d.oMf[m.getFrameId(r.base)].actInv(d.oMf[m.getFrameId(r.tip)]);
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0.0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

template <class E, class F>
void throws(F&& f) {
  bool thrown = false;
  try {
    f();
  } catch (const E& e) {
    thrown = true;
    const morphik::Error& base = e;
    CHECK(std::string(base.what()).find('\n') == std::string::npos);
  }
  CHECK(thrown);
}

}  // namespace

TEST_CASE("the C++ import gives the Python import's chain and canonical form (fixtures, 1e-12)") {
  for (const Robot& r : kRobots) {
    if (!fixtures::available(r.name)) {
      MESSAGE("parity fixtures not written (MORPHIK_CPP_FIXTURES); skipped");
      return;
    }
    CAPTURE(r.name);
    const fixtures::Fixture f = fixtures::load(r.name);
    const pinocchio::Model model = load(r);
    const morphik::ImportedChain ic = morphik::import_chain(model, r.tip, r.base);
    CHECK(max_abs_diff(ic.chain.w, f.a("w").v) < 1e-12);
    CHECK(max_abs_diff(ic.chain.p, f.a("p").v) < 1e-12);
    CHECK(max_abs_diff(ic.chain.lower, f.a("lower").v) < 1e-12);
    CHECK(max_abs_diff(ic.chain.upper, f.a("upper").v) < 1e-12);
    CHECK(max_abs_diff(std::vector<double>(ic.chain.M.begin(), ic.chain.M.end()), f.a("M").v) < 1e-12);
    CHECK(ic.map.nq == (int)f.a("nq").v[0]);
    for (size_t i = 0; i < ic.map.idx_q.size(); ++i) CHECK(ic.map.idx_q[i] == (int)f.a("idx_q").v[i]);
    morphik::SolverOptions o;
    o.seeds = morphik::SeedSource::Uniform;
    const morphik::Solver s(model, r.tip, r.base, o);
    const morphik::Chain& c = s.canonical();
    CHECK(max_abs_diff(c.w, f.a("can_w").v) < 1e-12);
    CHECK(max_abs_diff(c.p, f.a("can_p").v) < 1e-12);
    CHECK(max_abs_diff(c.lower, f.a("can_lower").v) < 1e-12);
    CHECK(max_abs_diff(c.upper, f.a("can_upper").v) < 1e-12);
    CHECK(max_abs_diff(std::vector<double>(c.M.begin(), c.M.end()), f.a("can_M").v) < 1e-12);
    CHECK(max_abs_diff(std::vector<double>(s.base(), s.base() + 16), f.a("can_base").v) < 1e-12);
    CHECK(max_abs_diff(std::vector<double>(s.offsets(), s.offsets() + s.n()), f.a("can_offsets").v) < 1e-12);
    CHECK(max_abs_diff(std::vector<double>(s.flips(), s.flips() + s.n()), f.a("can_flips").v) == 0.0);
    CHECK(std::abs(s.scale() - f.a("can_scale").v[0]) < 1e-12);
  }
}

TEST_CASE("Panda, UR5 and xArm7 solve FK targets (default options, model seeds), judged by Pinocchio") {
  for (const Robot& r : kRobots) {
    CAPTURE(r.name);
    const pinocchio::Model model = load(r);
    pinocchio::Data data(model);
    morphik::Solver solver(model, r.tip, r.base);
    std::mt19937 gen(7);
    int solved = 0, claimed_wrongly = 0, total = 32;
    Eigen::VectorXd q_last;
    for (int k = 0; k < total; ++k) {
      Eigen::VectorXd q = pinocchio::randomConfiguration(model);
      const pinocchio::SE3 target = tip_pose(model, data, q, r);
      const morphik::IKResult res = solver.solve(target);
      REQUIRE(res.q.size() == model.nq);
      const pinocchio::SE3 got = tip_pose(model, data, res.q, r);
      const double ep = (got.translation() - target.translation()).norm();
      const double eo = pinocchio::log3(got.rotation().transpose() * target.rotation()).norm();
      bool inside = true;  // the chain's bounded joints within their limits (off the chain: neutral)
      const morphik::JointMap& map = solver.chain().map;
      for (size_t i = 0; i < map.idx_q.size(); ++i) {
        const int j = map.idx_q[i];
        if (!map.continuous[i])
          inside = inside && res.q[j] >= model.lowerPositionLimit[j] && res.q[j] <= model.upperPositionLimit[j];
      }
      const bool ok = ep < 1e-3 && eo < 0.017453292519943295 && inside;
      solved += ok;
      claimed_wrongly += res.converged && !ok;
      CHECK(std::abs(ep - res.position_error) < 1e-6);
      q_last = res.q;
    }
    CHECK(solved >= 32);  // >= 99% of 32
    CHECK(claimed_wrongly == 0);
    // tracking along small steps, q_init the last answer
    int tracked = 0;
    Eigen::VectorXd q = q_last;
    std::normal_distribution<double> step(0.0, 0.02);
    morphik::IKResult res;
    for (int k = 0; k < 32; ++k) {
      Eigen::VectorXd next = q;
      for (int i = 0; i < model.nq; ++i) next[i] += step(gen);
      next = next.cwiseMax(model.lowerPositionLimit).cwiseMin(model.upperPositionLimit);
      const pinocchio::SE3 target = tip_pose(model, data, next, r);
      solver.solve(target, q, res);
      const pinocchio::SE3 got = tip_pose(model, data, res.q, r);
      tracked += res.converged && (got.translation() - target.translation()).norm() < 1e-3;
      q = res.q;
    }
    CHECK(tracked == 32);
    // sample: every converged sample reaches the target by Pinocchio
    const pinocchio::SE3 target = tip_pose(model, data, pinocchio::randomConfiguration(model), r);
    int conv = 0;
    for (const morphik::IKResult& s : solver.sample(target, 64)) {
      if (!s.converged) continue;
      ++conv;
      CHECK((tip_pose(model, data, s.q, r).translation() - target.translation()).norm() < 1e-3);
    }
    CHECK(conv > 0);
  }
}

TEST_CASE("bad input through the Pinocchio interface throws morphik::Error subclasses") {
  const pinocchio::Model model = load(kRobots[0]);
  throws<morphik::UnknownFrame>([&] { morphik::Solver s(model, "no_such_tip"); });
  try {
    morphik::Solver s(model, "panda_hand_tc");
  } catch (const morphik::UnknownFrame& e) {
    CHECK(e.frame == "panda_hand_tc");
    CHECK(e.role == "tip");
    CHECK(std::string(e.what()).find("panda_hand_tcp") != std::string::npos);  // the closest names
  }
  throws<morphik::UnknownFrame>([&] { morphik::Solver s(model, "panda_hand_tcp", "no_such_base"); });
  throws<morphik::InvalidChain>([&] { morphik::Solver s(model, "panda_link0", "panda_hand_tcp"); });  // not above
  throws<morphik::InvalidChain>([&] { morphik::Solver s(model, "panda_hand_tcp", "panda_hand"); });   // no joint
  throws<morphik::InvalidChain>([&] { morphik::Solver s(model, "panda_link4", "panda_link0"); });     // 4 joints
  // a prismatic joint on the chain
  pinocchio::Model bad;
  pinocchio::JointIndex j = 0;
  for (int i = 0; i < 7; ++i) {
    pinocchio::SE3 place(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, 0.1));
    if (i == 3)
      j = bad.addJoint(j, pinocchio::JointModelPZ(), place, "slide");
    else
      j = bad.addJoint(j, pinocchio::JointModelRY(), place, "j" + std::to_string(i));
    bad.addJointFrame(j);
  }
  bad.addFrame(pinocchio::Frame("tool", j, 0, pinocchio::SE3::Identity(), pinocchio::OP_FRAME));
  try {
    morphik::Solver s(bad, "tool");
    CHECK(false);
  } catch (const morphik::UnsupportedJoint& e) {
    CHECK(e.joint == "slide");
    CHECK(e.kind == "prismatic");
  }
  morphik::Solver solver(model, "panda_hand_tcp", "panda_link0");
  pinocchio::Data data(model);
  pinocchio::SE3 nan = tip_pose(model, data, pinocchio::neutral(model), kRobots[0]);
  nan.translation()[1] = std::nan("");
  throws<morphik::InvalidTarget>([&] { solver.solve(nan); });
  const pinocchio::SE3 ok = tip_pose(model, data, pinocchio::neutral(model), kRobots[0]);
  throws<morphik::InvalidArgument>([&] { solver.solve(ok, Eigen::VectorXd::Zero(model.nq - 1)); });
  throws<morphik::InvalidArgument>([&] { solver.solve(ok, Eigen::VectorXd::Zero(model.nq + 3)); });
  // and it still solves
  CHECK(solver.solve(ok).converged);
}
