// Reader of the parity fixtures tests/test_cpp_fixtures.py writes: `name ndim d0 d1 ...` then the values on the
// next line (float64 repr), or `name s` then a string. The folder is $MORPHIK_CPP_FIXTURES.
#pragma once
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "morphik/chain.hpp"

namespace fixtures {

struct Array {
  std::vector<long> shape;
  std::vector<double> v;
};

struct Fixture {
  std::map<std::string, Array> arrays;
  std::map<std::string, std::string> strings;
  const Array& a(const std::string& k) const {
    auto it = arrays.find(k);
    if (it == arrays.end()) throw std::runtime_error("fixture lacks " + k);
    return it->second;
  }
  const std::string& s(const std::string& k) const {
    auto it = strings.find(k);
    if (it == strings.end()) throw std::runtime_error("fixture lacks " + k);
    return it->second;
  }
  bool has(const std::string& k) const { return arrays.count(k) || strings.count(k); }
};

// The fixtures folder, or "" when the parity fixtures were not written (the parity tests are skipped).
inline std::string dir() {
  const char* d = std::getenv("MORPHIK_CPP_FIXTURES");
  return d ? d : "";
}

inline bool available(const std::string& robot) {
  if (dir().empty()) return false;
  std::ifstream f(dir() + "/" + robot + ".txt");
  return (bool)f;
}

inline Fixture load(const std::string& robot) {
  std::ifstream f(dir() + "/" + robot + ".txt");
  if (!f) throw std::runtime_error("no fixture for " + robot + " in " + dir());
  Fixture out;
  std::string head, body;
  while (std::getline(f, head) && std::getline(f, body)) {
    std::istringstream h(head);
    std::string name, kind;
    h >> name >> kind;
    if (kind == "s") {
      out.strings[name] = body;
      continue;
    }
    Array a;
    const int nd = std::stoi(kind);
    for (int i = 0; i < nd; ++i) {
      long d;
      h >> d;
      a.shape.push_back(d);
    }
    std::istringstream b(body);
    std::string tok;
    while (b >> tok) a.v.push_back(std::strtod(tok.c_str(), nullptr));
    out.arrays[name] = a;
  }
  return out;
}

// The Python import's chain and map, as the Python Solver hands them to C++.
inline morphik::ImportedChain chain_of(const Fixture& f) {
  morphik::ImportedChain ic;
  const auto& w = f.a("w").v;
  ic.chain.n = (int)f.a("lower").v.size();
  ic.chain.w = w;
  ic.chain.p = f.a("p").v;
  ic.chain.lower = f.a("lower").v;
  ic.chain.upper = f.a("upper").v;
  for (int i = 0; i < 16; ++i) ic.chain.M[i] = f.a("M").v[i];
  ic.map.nq = (int)f.a("nq").v[0];
  for (double x : f.a("idx_q").v) ic.map.idx_q.push_back((int)x);
  for (double x : f.a("continuous").v) ic.map.continuous.push_back(x != 0.0);
  ic.map.q_ref = Eigen::Map<const Eigen::VectorXd>(f.a("q_ref").v.data(), ic.map.nq);
  ic.name = f.s("name");
  ic.base = f.s("base");
  ic.tip = f.s("tip");
  for (int i = 0; i < ic.chain.n; ++i) ic.map.joint_names.push_back("joint" + std::to_string(i));
  return ic;
}

}  // namespace fixtures
