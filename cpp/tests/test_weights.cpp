// The weights file reader and the robot encoding: bad files raise CheckpointError; the encoding and the forward
// pass of the shipped prior agree with torch (the parity fixtures) to 1e-5.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "fixtures.hpp"
#include "morphik/errors.hpp"
#include "morphik/onestep.hpp"
#include "morphik/weights.hpp"

using namespace morphik;

namespace {

// A safetensors file of one F16 tensor "t" of shape (2,) with the given metadata.
std::string file_with(const std::string& meta, const std::string& dtype = "F16", std::uint16_t a = 0x3C00,
                      std::uint16_t b = 0xC000) {
  const int width = dtype == "F32" ? 4 : 2;
  std::string header = "{\"__metadata__\":" + meta + ",\"t\":{\"dtype\":\"" + dtype +
                       "\",\"shape\":[2],\"data_offsets\":[0," + std::to_string(2 * width) + "]}}";
  std::string out(8, '\0');
  const std::uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out[i] = (char)((n >> (8 * i)) & 0xFF);
  out += header;
  if (width == 2) {
    out += (char)(a & 0xFF);
    out += (char)(a >> 8);
    out += (char)(b & 0xFF);
    out += (char)(b >> 8);
  } else {
    out += std::string(8, '\0');
  }
  return out;
}

const std::string kConfig =
    "{\"format\":\"morphik-onestep\",\"format_version\":\"1\",\"model_config\":\"{\\\"d_model\\\": 8, "
    "\\\"n_layers\\\": 1, \\\"n_heads\\\": 2, \\\"ff_mult\\\": 2, \\\"cond_dim\\\": 4, \\\"head_width\\\": 4, "
    "\\\"head_blocks\\\": 1, \\\"head_mlp_mult\\\": 2, \\\"n_max\\\": 9, \\\"kind\\\": \\\"onestep\\\"}\"}";

}  // namespace

TEST_CASE("a weights file: F16 entries convert exactly, the config is read") {
  const std::string f = file_with(kConfig, "F16", 0x3C00, 0x8001);  // 1.0 and the smallest negative subnormal
  const OneStepModel m = parse_weights(f.data(), f.size(), "mem");
  CHECK(m.config.d_model == 8);
  CHECK(m.config.n_max == 9);
  const Tensor& t = m.get("t", {2});
  CHECK(t.data[0] == 1.0f);
  CHECK(t.data[1] == -std::ldexp(1.0f, -24));
  CHECK_THROWS_AS(m.get("t", {3}), CheckpointError);
  CHECK_THROWS_AS(m.get("missing", {2}), CheckpointError);
  const std::string g = file_with(kConfig, "F16", 0x7BFF, 0x0400);  // 65504 and the smallest normal
  const OneStepModel m2 = parse_weights(g.data(), g.size(), "mem");
  CHECK(m2.get("t", {2}).data[0] == 65504.0f);
  CHECK(m2.get("t", {2}).data[1] == std::ldexp(1.0f, -14));
}

TEST_CASE("bad weights files raise CheckpointError, never undefined behaviour") {
  auto bad = [](const std::string& bytes) {
    CHECK_THROWS_AS(parse_weights(bytes.data(), bytes.size(), "mem"), CheckpointError);
  };
  bad("");
  bad("1234567");
  bad(std::string("\xff\xff\xff\xff\xff\xff\xff\x7f", 8) + "{}");          // header size beyond the file
  bad(file_with("{\"format\":\"other\"}"));                                 // not a morphik file
  bad(file_with(kConfig, "F64"));                                           // a dtype we do not read
  bad(file_with(kConfig, "F16", 0x7C00));                                   // inf
  bad(file_with(kConfig, "F16", 0x7E00));                                   // NaN
  std::string trunc = file_with(kConfig);
  bad(trunc.substr(0, trunc.size() - 1));                                   // data cut short
  std::string broken = file_with(kConfig);
  broken[20] = '}';                                                         // JSON broken
  bad(broken);
  const std::string flow = file_with(
      "{\"format\":\"morphik-onestep\",\"format_version\":\"1\",\"model_config\":\"{\\\"kind\\\": \\\"flow\\\"}\"}");
  bad(flow);
  CHECK_THROWS_AS(load_weights("/nonexistent/weights.safetensors"), CheckpointError);
  try {
    load_weights("/nonexistent/weights.safetensors");
  } catch (const CheckpointError& e) {
    CHECK(e.path == "/nonexistent/weights.safetensors");
    CHECK(std::string(e.what()).find('\n') == std::string::npos);
  }
}

TEST_CASE("the shipped weights are found beside the library") {
  const std::string path = default_weights_path();
  CHECK(path.find(std::string(kDefaultModel) + ".safetensors") != std::string::npos);
  const OneStepModel m = load_weights(path);
  CHECK(m.config.n_max == 9);
  CHECK(m.tensors.count("cond.0.weight") == 1);
}

TEST_CASE("robot encoding and forward pass agree with torch (fixtures, 1e-5)") {
  for (const char* robot : {"panda", "ur5", "xarm7"}) {
    if (!fixtures::available(robot)) {
      MESSAGE("parity fixtures not written (MORPHIK_CPP_FIXTURES); skipped");
      return;
    }
    CAPTURE(robot);
    const fixtures::Fixture f = fixtures::load(robot);
    const OneStepModel model = load_weights(f.s("weights"));
    Chain can;
    can.n = (int)f.a("can_lower").v.size();
    can.w = f.a("can_w").v;
    can.p = f.a("can_p").v;
    can.lower = f.a("can_lower").v;
    can.upper = f.a("can_upper").v;
    for (int i = 0; i < 16; ++i) can.M[i] = f.a("can_M").v[i];
    const OneStepWeights w = encode_robot(model, can);
    const auto &keys = f.a("enc_keys").v, &values = f.a("enc_values").v, &cond = f.a("enc_cond_part").v;
    REQUIRE(w.keys.size() == keys.size());
    REQUIRE(w.values.size() == values.size());
    REQUIRE(w.cond_part.size() == cond.size());
    double worst = 0.0;
    for (size_t i = 0; i < keys.size(); ++i) {
      worst = std::max(worst, std::abs(w.keys[i] - keys[i]) / std::max(1.0, std::abs(keys[i])));
      worst = std::max(worst, std::abs(w.values[i] - values[i]) / std::max(1.0, std::abs(values[i])));
    }
    for (size_t i = 0; i < cond.size(); ++i)
      worst = std::max(worst, std::abs(w.cond_part[i] - cond[i]) / std::max(1.0, std::abs(cond[i])));
    CHECK(worst < 1e-5);
    const OneStepForward fwd(w);
    const auto& Tc = f.a("fwd_Tc");
    const auto& zd = f.a("fwd_z").v;
    const auto& x = f.a("fwd_x").v;
    const long B = Tc.shape[0], S = f.a("fwd_z").shape[1];
    std::vector<float> z(zd.begin(), zd.end()), out(x.size());
    fwd.forward(Tc.v.data(), z.data(), B, S, out.data(), 1);
    double worst_x = 0.0;
    for (size_t i = 0; i < x.size(); ++i) worst_x = std::max(worst_x, std::abs(out[i] - x[i]) / std::max(1.0, std::abs(x[i])));
    CHECK(worst_x < 1e-5);
    MESSAGE(std::string(robot) << ": encoding " << worst << ", forward " << worst_x);
  }
}

TEST_CASE("the half-weight kernels (one target, a few samples) give the float kernels' result") {
  const auto isas = OneStepForward::available_isas();
  if (isas.back() == "generic") {
    MESSAGE("no AVX2 kernels on this build or CPU; skipped");
    return;
  }
  const OneStepModel model = load_weights(default_weights_path());
  Chain can;  // a 7-joint toy chain: alternating z and y axes along x, unit reach
  can.n = 7;
  for (int i = 0; i < 7; ++i) {
    const double w[3] = {0.0, i % 2 ? 1.0 : 0.0, i % 2 ? 0.0 : 1.0};
    for (int k = 0; k < 3; ++k) can.w.push_back(w[k]);
    const double p[3] = {i / 8.0, 0.0, 0.0};
    for (int k = 0; k < 3; ++k) can.p.push_back(p[k]);
    can.lower.push_back(-2.0);
    can.upper.push_back(2.0);
  }
  for (int i = 0; i < 16; ++i) can.M[i] = (i % 5 == 0) ? 1.0 : 0.0;
  can.M[3] = 1.0;
  const OneStepForward fast(encode_robot(model, can), isas.back());
  const OneStepForward plain(encode_robot(model, can), "generic");
  const OneStepForward q8(encode_robot(model, can), isas.back(), true);
  CHECK(fast.reads_halves());   // the shipped weights are stored as halves
  CHECK(!plain.reads_halves());
  CHECK(q8.reads_int8());
  CHECK(!fast.reads_int8());
  CHECK(!OneStepForward(encode_robot(model, can), "generic", true).reads_int8());  // float kernels: no int8
  std::mt19937 gen(3);
  std::normal_distribution<float> normal;
  for (long S : {1L, 2L, 3L, 6L, 8L, 16L, 40L}) {  // every small-call template, then larger calls
    CAPTURE(S);
    double Tc[16] = {0, -1, 0, 0.3, 1, 0, 0, 0.2, 0, 0, 1, 0.4, 0, 0, 0, 1};
    std::vector<float> z(9 * S), a(9 * S), b(9 * S);
    for (auto& v : z) v = normal(gen);
    fast.forward(Tc, z.data(), 1, S, a.data(), 1);
    plain.forward(Tc, z.data(), 1, S, b.data(), 1);
    double worst = 0.0, size = 0.0;
    for (long i = 0; i < 9 * S; ++i) {
      worst = std::max(worst, (double)std::abs(a[i] - b[i]));
      size = std::max(size, (double)std::abs(b[i] - z[i]));
    }
    CHECK(size > 0.1);   // the network moves the noise: the comparison is not of the identity
    CHECK(worst < 1e-5);
    // int8: the rounding moves the outputs a little, never by much (seeds, polished afterwards; the raw accuracy
    // over many targets is compared in tests/test_forward_int8.py)
    std::vector<float> c(9 * S);
    q8.forward(Tc, z.data(), 1, S, c.data(), 1);
    double worst8 = 0.0, mean8 = 0.0;
    for (long i = 0; i < 9 * S; ++i) {
      worst8 = std::max(worst8, (double)std::abs(c[i] - b[i]));
      mean8 += std::abs(c[i] - b[i]) / (9.0 * S);
    }
    CHECK(worst8 > 0.0);  // it is another computation
    CHECK(worst8 < 0.25);
    CHECK(mean8 < 0.02);
  }
}
