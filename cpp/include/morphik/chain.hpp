// A chain as morphik solves it, owned: n revolute joints as screw axes in the base frame, their limits, the home
// tool pose, and how the chain's angles map onto the source model's configuration vector. What the Pinocchio
// import (morphik/pinocchio.hpp, header-only) produces and what morphik::Solver is built from; no Pinocchio types.
#pragma once
#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "morphik/types.hpp"

namespace morphik {

// n joints: w (n,3) unit axis directions and p (n,3) a point on each axis, row-major, in the base frame with every
// chain joint at its own zero; lower/upper (n) [rad]; M the tool pose at zero (row-major 4x4).
struct Chain {
  int n = 0;
  std::vector<double> w, p, lower, upper;
  std::array<double, 16> M{};
  ChainView view() const { return ChainView{n, w.data(), p.data(), M.data()}; }
};

// Chain angles <-> the model's q: chain joint i sits at q[idx_q[i]] (a continuous joint at q[idx_q[i]] = cos,
// q[idx_q[i] + 1] = sin); every other entry of q comes from q_ref.
struct JointMap {
  int nq = 0;
  std::vector<int> idx_q;
  std::vector<unsigned char> continuous;  // (n) 1 for a continuous joint
  Eigen::VectorXd q_ref;                  // (nq)
  std::vector<std::string> joint_names;   // (n) base to tip

  // q (nq) = q_ref with the chain angles (n) written in.
  void to_q(const double* angles, double* q) const;
  // Chain angles (n) of q (nq): atan2(sin, cos) for continuous joints.
  void from_q(const double* q, double* angles) const;
};

// The chain of one base -> tip path of a model, with its map and a label for messages.
struct ImportedChain {
  Chain chain;
  JointMap map;
  std::string name;  // "<model>:<base>-><tip>"
  std::string base, tip;
};

constexpr int kMinDof = 6;  // the joint counts the shipped model handles
constexpr int kMaxDof = 9;

// The chain as the network sees it: each joint's range capped at one turn around its middle, [mid - pi, mid + pi].
// The network was trained on ranges of at most one turn (the zoo's half-ranges reach pi); a joint with more (a UR
// arm's +-2 pi) draws every arm shape within one turn, and the seeds stay within its true limits.
Chain network_view(const Chain& canonical);

}  // namespace morphik
