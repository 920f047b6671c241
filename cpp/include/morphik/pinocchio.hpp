// The chain of a pinocchio::Model, header-only (the compiled morphik library never links Pinocchio): every joint
// on the path base -> tip as screw axes in the base frame with the chain joints at their own zero, their limits,
// the tool pose, and the map onto the model's q. The same chain as the Python importer
// (python/morphik/pinocchio_import.py, chain_from_pinocchio), with the same checks and errors:
//
// - supported chain joints: revolute (RX, RY, RZ, RevoluteUnaligned) and continuous (RUBX, RUBY, RUBZ,
//   RevoluteUnboundedUnaligned: limits +-pi, q stored as cos/sin); URDF fixed joints are frames and fold in;
// - a revolute limit at or beyond 1e10 in magnitude (or not finite) is "no limit": that side becomes -pi / +pi
//   (or the other side -+ 2 pi);
// - a mimic joint on the chain, or one whose leader is on the chain, is UnsupportedJoint. A Model knows its mimic
//   joints only when built with mimic = true; pass `mimic_joints` ({follower, leader} names) otherwise.
#pragma once
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include "morphik/chain.hpp"
#include "morphik/errors.hpp"

namespace morphik {

namespace pinocchio_detail {

constexpr double kNoLimit = 1e10;
constexpr double kAxisTol = 1e-9;
inline const char* supported_text() {
  return "revolute (RX, RY, RZ, RevoluteUnaligned) or continuous (RUBX, RUBY, RUBZ, RevoluteUnboundedUnaligned)";
}

inline std::string joint_kind(const std::string& sn) {
  static const std::map<std::string, std::string> kinds = {
      {"JointModelRX", "revolute"}, {"JointModelRY", "revolute"}, {"JointModelRZ", "revolute"},
      {"JointModelRevoluteUnaligned", "revolute"}, {"JointModelRUBX", "continuous"},
      {"JointModelRUBY", "continuous"}, {"JointModelRUBZ", "continuous"},
      {"JointModelRevoluteUnboundedUnaligned", "continuous"}, {"JointModelPX", "prismatic"},
      {"JointModelPY", "prismatic"}, {"JointModelPZ", "prismatic"}, {"JointModelPrismaticUnaligned", "prismatic"},
      {"JointModelPlanar", "planar"}, {"JointModelSpherical", "spherical"}, {"JointModelSphericalZYX", "spherical"},
      {"JointModelFreeFlyer", "free-flyer"}, {"JointModelTranslation", "translation"}, {"JointModelHX", "helical"},
      {"JointModelHY", "helical"}, {"JointModelHZ", "helical"}, {"JointModelHelicalUnaligned", "helical"},
      {"JointModelUniversal", "universal"}, {"JointModelComposite", "composite"},
      {"JointModelEllipsoid", "ellipsoid"}};
  if (sn.rfind("JointModelMimic", 0) == 0) return "mimic";
  const auto it = kinds.find(sn);
  return it == kinds.end() ? sn : it->second;
}

// Similarity in [0, 1] of two names (1 - edit distance / longer length), for "closest frame names".
inline double similarity(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diag = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  const size_t len = std::max(a.size(), b.size());
  return len == 0 ? 1.0 : 1.0 - (double)row[b.size()] / (double)len;
}

template <class Model>
std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& s : names) out += (out.empty() ? "" : ", ") + s;
  return out;
}

template <class Model>
int frame_id(const Model& model, const std::string& name, const char* role) {
  if (model.existFrame(name)) return (int)model.getFrameId(name);
  std::vector<std::string> names;
  for (const auto& f : model.frames) names.push_back(f.name);
  std::sort(names.begin(), names.end());
  names.erase(std::unique(names.begin(), names.end()), names.end());
  std::vector<std::pair<double, std::string>> close;
  for (const auto& s : names) {
    const double r = similarity(name, s);
    if (r >= 0.4) close.emplace_back(-r, s);
  }
  std::stable_sort(close.begin(), close.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::string> shown;
  for (size_t i = 0; i < close.size() && i < 6; ++i) shown.push_back(close[i].second);
  std::string hint;
  if (!shown.empty()) {
    hint = "closest frame names: " + joined<Model>(shown);
  } else {
    std::vector<std::string> first(names.begin(), names.begin() + std::min<size_t>(40, names.size()));
    hint = "frame names: " + joined<Model>(first) + (names.size() > 40 ? " ..." : "");
  }
  throw UnknownFrame(std::string(role) + " frame '" + name + "' does not exist in model '" + model.name + "'; " + hint,
                     name, role);
}

// Links on the path from the root to the tip frame that a joint separates from the tip, root first (the nearest 12).
template <class Model>
std::vector<std::string> ancestor_bodies(const Model& model, int tip_id) {
  std::vector<std::string> names;
  const int tip_joint = (int)model.frames[tip_id].parentJoint;
  std::vector<char> seen(model.frames.size(), 0);
  for (int f = tip_id; !seen[f];) {
    seen[f] = 1;
    const auto& fr = model.frames[f];
    if (fr.type == pinocchio::BODY && (int)fr.parentJoint != tip_joint) names.push_back(fr.name);
    if (f == 0) break;
    f = (int)fr.parentFrame;
  }
  std::reverse(names.begin(), names.end());
  if (names.size() > 12) {
    names.erase(names.begin(), names.end() - 12);
    names.insert(names.begin(), "...");
  }
  return names;
}

template <class M, class = void>
struct has_mimic_lists : std::false_type {};
template <class M>
struct has_mimic_lists<M, std::void_t<decltype(std::declval<const M&>().mimicking_joints),
                                      decltype(std::declval<const M&>().mimicked_joints)>> : std::true_type {};

// {follower: leader} of the mimic joints the model knows of (leader "" when unknown).
template <class Model>
std::map<std::string, std::string> model_mimic_joints(const Model& model) {
  std::map<std::string, std::string> out;
  for (int j = 1; j < (int)model.njoints; ++j)
    if (joint_kind(model.joints[j].shortname()) == "mimic") out[model.names[j]] = "";
  if constexpr (has_mimic_lists<Model>::value) {
    for (size_t k = 0; k < model.mimicking_joints.size() && k < model.mimicked_joints.size(); ++k)
      out[model.names[model.mimicking_joints[k]]] = model.names[model.mimicked_joints[k]];
  }
  return out;
}

}  // namespace pinocchio_detail

// The base -> tip chain of `model` (base "": the model's root) with its checks: UnknownFrame (tip or base not a
// frame), InvalidChain (the base is not an ancestor of the tip, no joint between them, lower > upper limits),
// UnsupportedJoint (a chain joint that is not revolute/continuous, a mimic joint or a mimic joint's leader).
// q_ref (model.nq): the configuration of the joints off the chain (default pinocchio::neutral(model)).
// mimic_joints: mimic joints the model does not know of, {follower: leader} ("" when unknown). The joint count is
// checked by the Solver (6 to 9).
template <class Scalar, int Options, template <typename, int> class JointCollectionTpl>
ImportedChain import_chain(const pinocchio::ModelTpl<Scalar, Options, JointCollectionTpl>& model,
                           const std::string& tip, const std::string& base = "",
                           const Eigen::VectorXd* q_ref = nullptr,
                           const std::map<std::string, std::string>& mimic_joints = {}) {
  using Model = pinocchio::ModelTpl<Scalar, Options, JointCollectionTpl>;
  namespace d = pinocchio_detail;
  const int tip_id = d::frame_id(model, tip, "tip");
  const int base_id = base.empty() ? 0 : d::frame_id(model, base, "base");
  const std::string base_name = model.frames[base_id].name;
  const std::string where = "the chain '" + base_name + "' -> '" + tip + "' of model '" + model.name + "'";
  // path
  std::vector<int> ids;
  const int jb = (int)model.frames[base_id].parentJoint;
  for (int j = (int)model.frames[tip_id].parentJoint; j != jb; j = (int)model.parents[j]) {
    if (j == 0)
      throw InvalidChain("base frame '" + base_name + "' is not an ancestor of tip frame '" + tip + "' in model '" +
                         model.name + "' (base moves with joint '" + model.names[jb] +
                         "', which is not on the path from the root to the tip); valid bases are frames on that "
                         "path: " + d::joined<Model>(d::ancestor_bodies(model, tip_id)));
    ids.push_back(j);
  }
  std::reverse(ids.begin(), ids.end());
  if (ids.empty())
    throw InvalidChain("no joint between base frame '" + base_name + "' and tip frame '" + tip + "' in model '" +
                       model.name + "' (both move with joint '" + model.names[model.frames[tip_id].parentJoint] +
                       "'); choose a base further up, e.g. one of: " +
                       d::joined<Model>(d::ancestor_bodies(model, tip_id)));
  // mimic joints
  std::map<std::string, std::string> mimic = d::model_mimic_joints(model);
  for (const auto& [f, l] : mimic_joints) mimic[f] = l;
  std::vector<std::string> names;
  for (int j : ids) names.push_back(model.names[j]);
  for (const auto& jn : names) {
    const auto it = mimic.find(jn);
    if (it != mimic.end())
      throw UnsupportedJoint("joint '" + jn + "' (mimic" + (it->second.empty() ? "" : " of '" + it->second + "'") +
                                 ") lies on " + where +
                                 "; morphik solves every chain angle as free, but a mimic joint follows its leader. "
                                 "Choose a base below it or a tip above it",
                             jn, "mimic");
  }
  for (const auto& [follower, lead] : mimic)
    if (!lead.empty() && std::find(names.begin(), names.end(), lead) != names.end())
      throw UnsupportedJoint("joint '" + follower + "' mimics chain joint '" + lead + "' of " + where +
                                 "; mimic joints tied to the chain are not supported (morphik solves the chain's "
                                 "angles as free and does not move followers along). Choose a base or tip whose "
                                 "chain does not include '" + lead + "'",
                             follower, "mimic");
  std::vector<unsigned char> continuous;
  for (int j : ids) {
    const std::string sn = model.joints[j].shortname();
    const std::string kind = d::joint_kind(sn);
    if (kind != "revolute" && kind != "continuous")
      throw UnsupportedJoint("joint '" + model.names[j] + "' (" + kind + ", " + sn + ") lies on the chain '" +
                                 base_name + "' -> '" + tip + "' of model '" + model.name +
                                 "'; chain joints must be " + d::supported_text() +
                                 ". Choose a base below it or a tip above it (joints off the chain are held at q_ref)",
                             model.names[j], kind);
    continuous.push_back(kind == "continuous");
  }

  ImportedChain out;
  JointMap& map = out.map;
  map.nq = (int)model.nq;
  map.q_ref = q_ref ? *q_ref : Eigen::VectorXd(pinocchio::neutral(model).template cast<double>());
  if (map.q_ref.size() != model.nq)
    throw InvalidArgument("q_ref must have model.nq = " + std::to_string(model.nq) + " entries, got " +
                          std::to_string(map.q_ref.size()));
  if (!map.q_ref.allFinite()) throw InvalidArgument("q_ref contains NaN or inf");
  map.continuous = continuous;
  map.joint_names = names;
  Eigen::VectorXd q0 = map.q_ref;
  for (size_t k = 0; k < ids.size(); ++k) {
    const int iq = (int)model.joints[ids[k]].idx_q();
    map.idx_q.push_back(iq);
    if (continuous[k]) {
      q0[iq] = 1.0;
      q0[iq + 1] = 0.0;
    } else {
      q0[iq] = 0.0;
    }
  }
  pinocchio::DataTpl<Scalar, Options, JointCollectionTpl> data(model);
  pinocchio::framesForwardKinematics(model, data, q0.template cast<Scalar>());
  const auto& oMb = data.oMf[base_id];
  const Eigen::Matrix3d Rb = oMb.rotation().template cast<double>();
  const Eigen::Vector3d tb = oMb.translation().template cast<double>();
  Chain& c = out.chain;
  c.n = (int)ids.size();
  for (size_t k = 0; k < ids.size(); ++k) {
    const int j = ids[k];
    const auto& jm = model.joints[j];
    auto jd = jm.createData();
    jm.calc(jd, q0.template cast<Scalar>());
    const Eigen::Matrix<double, 6, Eigen::Dynamic> S = jd.S().matrix().template cast<double>();
    const Eigen::Vector3d axis = S.col(0).template tail<3>();
    if (axis.norm() < d::kAxisTol || S.col(0).template head<3>().norm() > d::kAxisTol)
      throw UnsupportedJoint("joint '" + model.names[j] + "' (" + jm.shortname() +
                                 ") is not a pure rotation about its origin; chain joints must be " +
                                 d::supported_text(),
                             model.names[j], d::joint_kind(jm.shortname()));
    const Eigen::Matrix3d Ri = data.oMi[j].rotation().template cast<double>();
    const Eigen::Vector3d ti = data.oMi[j].translation().template cast<double>();
    const Eigen::Vector3d w = Rb.transpose() * (Ri * (axis / axis.norm()));
    const Eigen::Vector3d p = Rb.transpose() * (ti - tb);
    for (int i = 0; i < 3; ++i) {
      c.w.push_back(w[i]);
      c.p.push_back(p[i]);
    }
    double lo, hi;
    if (continuous[k]) {
      lo = -kPi;
      hi = kPi;
    } else {
      const int iq = (int)jm.idx_q();
      lo = (double)model.lowerPositionLimit[iq];
      hi = (double)model.upperPositionLimit[iq];
      const bool free_lo = !(std::isfinite(lo) && std::abs(lo) < d::kNoLimit);
      const bool free_hi = !(std::isfinite(hi) && std::abs(hi) < d::kNoLimit);
      if (free_lo && free_hi) {
        lo = -kPi;
        hi = kPi;
      } else if (free_lo) {
        lo = hi - 2 * kPi;
      } else if (free_hi) {
        hi = lo + 2 * kPi;
      } else if (lo > hi) {
        throw InvalidChain("joint '" + model.names[j] + "' on " + where + " has lower limit " + std::to_string(lo) +
                           " above upper limit " + std::to_string(hi) + "; fix the limits in the model");
      }
    }
    c.lower.push_back(lo);
    c.upper.push_back(hi);
  }
  const Eigen::Matrix4d M = oMb.actInv(data.oMf[tip_id]).toHomogeneousMatrix().template cast<double>();
  for (int r = 0; r < 4; ++r)
    for (int col = 0; col < 4; ++col) c.M[4 * r + col] = M(r, col);
  out.name = model.name + ":" + base_name + "->" + tip;
  out.base = base;
  out.tip = tip;
  return out;
}

namespace detail {
template <class Scalar, int Options, template <typename, int> class JointCollectionTpl>
struct PinocchioImport<pinocchio::ModelTpl<Scalar, Options, JointCollectionTpl>> {
  static ImportedChain import(const pinocchio::ModelTpl<Scalar, Options, JointCollectionTpl>& model,
                              const std::string& tip, const std::string& base) {
    return import_chain(model, tip, base);
  }
};
}  // namespace detail

}  // namespace morphik
