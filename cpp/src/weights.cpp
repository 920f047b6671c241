#include "morphik/weights.hpp"

#include <dlfcn.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>

#include "morphik/errors.hpp"

namespace morphik {

namespace {

// A minimal JSON reader for the safetensors header: objects, arrays, strings, numbers, true/false/null.
struct Json {
  enum Kind { Null, Bool, Number, String, Array, Object } kind = Null;
  double number = 0.0;
  std::string text;
  std::vector<Json> items;
  std::vector<std::pair<std::string, Json>> fields;
  const Json* find(const std::string& key) const {
    for (const auto& f : fields)
      if (f.first == key) return &f.second;
    return nullptr;
  }
};

class JsonParser {
 public:
  JsonParser(const std::string& s, const std::string& source) : s_(s), source_(source) {}
  Json parse() {
    Json v = value(0);
    skip();
    if (i_ != s_.size()) fail("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void fail(const std::string& why) const {
    throw CheckpointError("'" + source_ + "': its safetensors header is not valid JSON (" + why + " at byte " +
                              std::to_string(i_) + ")",
                          source_);
  }
  void skip() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\n' || s_[i_] == '\r' || s_[i_] == '\t')) ++i_;
  }
  char peek() {
    skip();
    if (i_ >= s_.size()) fail("unexpected end");
    return s_[i_];
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++i_;
  }
  Json value(int depth) {
    if (depth > 16) fail("nesting too deep");
    const char c = peek();
    Json v;
    if (c == '{') {
      v.kind = Json::Object;
      ++i_;
      if (peek() == '}') {
        ++i_;
        return v;
      }
      for (;;) {
        std::string key = string();
        expect(':');
        v.fields.emplace_back(std::move(key), value(depth + 1));
        if (peek() == ',') {
          ++i_;
          continue;
        }
        expect('}');
        return v;
      }
    }
    if (c == '[') {
      v.kind = Json::Array;
      ++i_;
      if (peek() == ']') {
        ++i_;
        return v;
      }
      for (;;) {
        v.items.push_back(value(depth + 1));
        if (peek() == ',') {
          ++i_;
          continue;
        }
        expect(']');
        return v;
      }
    }
    if (c == '"') {
      v.kind = Json::String;
      v.text = string();
      return v;
    }
    for (const char* word : {"true", "false", "null"}) {
      const size_t len = std::strlen(word);
      if (s_.compare(i_, len, word) == 0) {
        i_ += len;
        v.kind = word[0] == 'n' ? Json::Null : Json::Bool;
        v.number = word[0] == 't' ? 1.0 : 0.0;
        return v;
      }
    }
    const size_t start = i_;
    while (i_ < s_.size() && std::strchr("+-0123456789.eE", s_[i_]) != nullptr) ++i_;
    if (i_ == start) fail("unexpected character");
    v.kind = Json::Number;
    try {
      v.number = std::stod(s_.substr(start, i_ - start));
    } catch (const std::exception&) {
      fail("bad number");
    }
    return v;
  }
  std::string string() {
    expect('"');
    std::string out;
    while (i_ < s_.size() && s_[i_] != '"') {
      char c = s_[i_++];
      if (c == '\\') {
        if (i_ >= s_.size()) fail("unexpected end");
        const char e = s_[i_++];
        switch (e) {
          case '"': case '\\': case '/': out += e; break;
          case 'b': out += '\b'; break;
          case 'f': out += '\f'; break;
          case 'n': out += '\n'; break;
          case 'r': out += '\r'; break;
          case 't': out += '\t'; break;
          case 'u': {  // names and metadata are ASCII; keep the code point's low byte for anything else
            if (i_ + 4 > s_.size()) fail("bad escape");
            out += (char)std::stoi(s_.substr(i_, 4), nullptr, 16);
            i_ += 4;
            break;
          }
          default: fail("bad escape");
        }
      } else {
        out += c;
      }
    }
    if (i_ >= s_.size()) fail("unterminated string");
    ++i_;
    return out;
  }
  const std::string& s_;
  const std::string& source_;
  size_t i_ = 0;
};

float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = (std::uint32_t)(h & 0x8000u) << 16;
  std::uint32_t exp = (h >> 10) & 0x1Fu, mant = h & 0x3FFu, bits;
  if (exp == 0x1F) {
    bits = sign | 0x7F800000u | (mant << 13);  // inf / NaN
  } else if (exp == 0) {
    if (mant == 0) {
      bits = sign;
    } else {  // subnormal half: normalise
      int e = -1;
      do {
        ++e;
        mant <<= 1;
      } while ((mant & 0x400u) == 0);
      bits = sign | ((std::uint32_t)(127 - 15 - e) << 23) | ((mant & 0x3FFu) << 13);
    }
  } else {
    bits = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

int config_int(const Json& cfg, const char* key, const std::string& source) {
  const Json* v = cfg.find(key);
  if (v == nullptr || v->kind != Json::Number || v->number != std::floor(v->number) || v->number < 0 ||
      v->number > 1e6)
    throw CheckpointError("'" + source + "': model_config lacks a valid '" + key + "'", source);
  return (int)v->number;
}

std::string shape_text(const std::vector<long>& s) {
  std::string out = "(";
  for (size_t i = 0; i < s.size(); ++i) out += std::to_string(s[i]) + (i + 1 < s.size() ? ", " : "");
  return out + (s.size() == 1 ? ",)" : ")");
}

}  // namespace

const Tensor& OneStepModel::get(const std::string& name, const std::vector<long>& shape) const {
  const auto it = tensors.find(name);
  if (it == tensors.end()) throw CheckpointError("'" + source + "' lacks tensor '" + name + "'", source);
  if (it->second.shape != shape)
    throw CheckpointError("'" + source + "': tensor '" + name + "' has shape " + shape_text(it->second.shape) +
                              ", expected " + shape_text(shape),
                          source);
  return it->second;
}

OneStepModel parse_weights(const char* data, std::size_t size, const std::string& source) {
  auto bad = [&](const std::string& why) { return CheckpointError("'" + source + "' " + why, source); };
  if (size < 8) throw bad("is not a safetensors file (shorter than its 8-byte header size)");
  std::uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | (unsigned char)data[i];
  if (n > size - 8 || n > (1u << 26)) throw bad("is not a safetensors file (header size " + std::to_string(n) + ")");
  const std::string header(data + 8, (size_t)n);
  const char* bytes = data + 8 + n;
  const std::size_t nbytes = size - 8 - (size_t)n;
  const Json root = JsonParser(header, source).parse();
  if (root.kind != Json::Object) throw bad("has a safetensors header that is not a JSON object");
  const Json* meta = root.find("__metadata__");
  const Json* fmt = meta ? meta->find("format") : nullptr;
  const Json* cfg_text = meta ? meta->find("model_config") : nullptr;
  if (fmt == nullptr || fmt->kind != Json::String || fmt->text != "morphik-onestep" || cfg_text == nullptr ||
      cfg_text->kind != Json::String)
    throw bad("is not a morphik one-step weights file (its __metadata__ lacks format 'morphik-onestep' and a "
              "model_config)");
  const Json* ver = meta->find("format_version");
  if (ver == nullptr || ver->kind != Json::String || ver->text != "1")
    throw bad("has format_version " + (ver && ver->kind == Json::String ? ver->text : std::string("?")) +
              ", expected 1");
  const Json cfg = JsonParser(cfg_text->text, source).parse();
  if (cfg.kind != Json::Object) throw bad("has a model_config that is not a JSON object");
  const Json* kind = cfg.find("kind");
  if (kind != nullptr && (kind->kind != Json::String || kind->text != "onestep"))
    throw bad("holds a network of kind '" + (kind->kind == Json::String ? kind->text : std::string("?")) +
              "'; C++ runs one-step networks (kind 'onestep') only");
  OneStepModel m;
  m.source = source;
  OneStepConfig& c = m.config;
  c.d_model = config_int(cfg, "d_model", source);
  c.n_layers = config_int(cfg, "n_layers", source);
  c.n_heads = config_int(cfg, "n_heads", source);
  c.ff_mult = config_int(cfg, "ff_mult", source);
  c.cond_dim = config_int(cfg, "cond_dim", source);
  c.head_width = config_int(cfg, "head_width", source);
  c.head_blocks = config_int(cfg, "head_blocks", source);
  c.head_mlp_mult = config_int(cfg, "head_mlp_mult", source);
  c.n_max = config_int(cfg, "n_max", source);
  if (c.n_heads < 1 || c.d_model < 1 || c.d_model % c.n_heads != 0 || c.n_max < 1 || c.n_max > kMaxJoints)
    throw bad("has an inconsistent model_config (d_model, n_heads, n_max)");
  if (const Json* r = cfg.find("refine_width"); r != nullptr && !(r->kind == Json::Number && r->number == 0))
    throw bad("holds a network with a refinement stage (refine_width > 0), which the C++ forward pass does not "
              "run; its seeds come from torch (morphik.Solver does that itself)");
  for (const auto& [name, t] : root.fields) {
    if (name == "__metadata__") continue;
    const Json* dt = t.find("dtype");
    const Json* sh = t.find("shape");
    const Json* off = t.find("data_offsets");
    if (t.kind != Json::Object || !dt || dt->kind != Json::String || !sh || sh->kind != Json::Array || !off ||
        off->kind != Json::Array || off->items.size() != 2)
      throw bad("has a malformed entry for tensor '" + name + "'");
    Tensor out;
    double count = 1;
    for (const Json& d : sh->items) {
      if (d.kind != Json::Number || d.number < 0 || d.number != std::floor(d.number) || d.number > 1e9)
        throw bad("has a bad shape for tensor '" + name + "'");
      out.shape.push_back((long)d.number);
      count *= d.number;
    }
    const double b = off->items[0].number, e = off->items[1].number;
    const int width = dt->text == "F16" ? 2 : dt->text == "F32" ? 4 : 0;
    if (width == 0) throw bad("stores tensor '" + name + "' as " + dt->text + "; F16 and F32 are read");
    if (!(b >= 0 && e >= b && e <= (double)nbytes && e - b == count * width))
      throw bad("has data offsets of tensor '" + name + "' outside the file or of the wrong size");
    out.data.resize((size_t)count);
    const unsigned char* src = (const unsigned char*)bytes + (size_t)b;
    for (size_t i = 0; i < out.data.size(); ++i) {
      if (width == 2) {
        out.data[i] = half_to_float((std::uint16_t)(src[2 * i] | (src[2 * i + 1] << 8)));
      } else {
        const std::uint32_t bits = (std::uint32_t)src[4 * i] | ((std::uint32_t)src[4 * i + 1] << 8) |
                                   ((std::uint32_t)src[4 * i + 2] << 16) | ((std::uint32_t)src[4 * i + 3] << 24);
        std::memcpy(&out.data[i], &bits, 4);
      }
      if (!std::isfinite(out.data[i])) throw bad("has NaN or inf in tensor '" + name + "'");
    }
    m.tensors.emplace(name, std::move(out));
  }
  return m;
}

OneStepModel load_weights(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode))
    throw CheckpointError("no weights file at '" + path + "'", path);
  std::ifstream f(path, std::ios::binary);
  if (!f) throw CheckpointError("cannot open the weights file '" + path + "'", path);
  std::ostringstream ss;
  ss << f.rdbuf();
  const std::string bytes = ss.str();
  return parse_weights(bytes.data(), bytes.size(), path);
}

std::string default_weights_path() {
  Dl_info info;
  std::string lib;
  if (dladdr((void*)&default_weights_path, &info) != 0 && info.dli_fname != nullptr) lib = info.dli_fname;
  const std::string dir = lib.find('/') == std::string::npos ? "." : lib.substr(0, lib.rfind('/'));
  const std::string file = std::string(kDefaultModel) + ".safetensors";
  std::string tried;
  for (const std::string& cand : {dir + "/../models/" + file, dir + "/../share/morphik/models/" + file}) {
    struct stat st;
    if (stat(cand.c_str(), &st) == 0 && S_ISREG(st.st_mode)) return cand;
    tried += (tried.empty() ? "" : ", ") + cand;
  }
  throw CheckpointError("the shipped weights '" + file + "' are not beside the morphik library (looked at " + tried +
                            "); pass SolverOptions::weights",
                        dir);
}

// ---------------------------------------------------------------------------------------------------------------
namespace {

using Mat = std::vector<float>;  // row-major

// y (rows, out) = x (rows, in) W^T + b with W torch's (out, in); double accumulation.
void linear_t(const float* x, long rows, long in, const float* W, const float* b, long out, float* y) {
  for (long r = 0; r < rows; ++r)
    for (long o = 0; o < out; ++o) {
      double s = b ? b[o] : 0.0;
      for (long i = 0; i < in; ++i) s += (double)x[r * in + i] * W[o * in + i];
      y[r * out + o] = (float)s;
    }
}

void layer_norm(const float* x, long rows, long d, const float* g, const float* b, float* y) {
  for (long r = 0; r < rows; ++r) {
    double mu = 0.0, var = 0.0;
    for (long i = 0; i < d; ++i) mu += x[r * d + i];
    mu /= d;
    for (long i = 0; i < d; ++i) var += (x[r * d + i] - mu) * (x[r * d + i] - mu);
    var /= d;
    const double inv = 1.0 / std::sqrt(var + 1e-5);
    for (long i = 0; i < d; ++i) y[r * d + i] = (float)((x[r * d + i] - mu) * inv * g[i] + b[i]);
  }
}

// (in, out) copy of torch's (out, in) matrix W, appended to dst.
void append_transposed(const Tensor& W, std::vector<float>& dst) {
  const long out = W.shape[0], in = W.shape[1];
  for (long i = 0; i < in; ++i)
    for (long o = 0; o < out; ++o) dst.push_back(W.data[o * in + i]);
}

void append(const Tensor& t, std::vector<float>& dst) { dst.insert(dst.end(), t.data.begin(), t.data.end()); }

}  // namespace

OneStepWeights encode_robot(const OneStepModel& model, const Chain& chain) {
  const OneStepConfig& c = model.config;
  const long d = c.d_model, h = c.n_heads, dh = d / h, L = c.n_layers, ff = c.ff_mult * d, C = c.cond_dim,
             W = c.head_width, nb = c.head_blocks, mlp = c.head_mlp_mult * W, N = c.n_max, K = N + 1,
             n_mod = (3 * nb + 2) * W;
  if (chain.n < 1 || chain.n > N)
    throw InvalidChain("the network handles chains of 1 to " + std::to_string(N) + " joints, got " +
                       std::to_string(chain.n));
  auto get = [&](const std::string& name, std::vector<long> shape) -> const Tensor& { return model.get(name, shape); };

  // tokens: joints (masked) then the TCP, from the float32 chain as torch sees it
  std::vector<float> x((size_t)(K * d), 0.0f), valid(K, 0.0f);
  const Tensor &jw = get("joint_in.weight", {d, 8}), &jb = get("joint_in.bias", {d}),
               &je = get("joint_index.weight", {N, d});
  for (int k = 0; k < chain.n; ++k) {
    float in[8];
    for (int i = 0; i < 3; ++i) {
      in[i] = (float)chain.w[3 * k + i];
      in[3 + i] = (float)chain.p[3 * k + i];
    }
    in[6] = (float)chain.lower[k];
    in[7] = (float)chain.upper[k];
    linear_t(in, 1, 8, jw.data.data(), jb.data.data(), d, x.data() + k * d);
    for (long i = 0; i < d; ++i) x[k * d + i] += je.data[k * d + i];
    valid[k] = 1.0f;
  }
  {
    const auto& M = chain.M;
    const float in[9] = {(float)M[3], (float)M[7], (float)M[11], (float)M[0], (float)M[4],
                         (float)M[8], (float)M[1], (float)M[5], (float)M[9]};
    linear_t(in, 1, 9, get("tcp_in.weight", {d, 9}).data.data(), get("tcp_in.bias", {d}).data.data(), d,
             x.data() + N * d);
    valid[N] = 1.0f;
  }

  OneStepWeights w;
  w.size = OneStepSizes{(int)h, (int)d, (int)L, (int)ff, (int)K, (int)C, (int)W, (int)nb, (int)mlp, (int)N};
  std::vector<float> a(K * d), y(K * 3 * d), att(K * d), o(K * d), f(K * ff), s(K);
  const double scale = 1.0 / std::sqrt((double)dh);
  for (long l = 0; l < L; ++l) {
    const std::string p = "encoder.layers." + std::to_string(l) + ".";
    const Tensor &g1 = get(p + "norm1.weight", {d}), &b1 = get(p + "norm1.bias", {d}),
                 &win = get(p + "self_attn.in_proj_weight", {3 * d, d}),
                 &bin = get(p + "self_attn.in_proj_bias", {3 * d}),
                 &wo = get(p + "self_attn.out_proj.weight", {d, d}), &bo = get(p + "self_attn.out_proj.bias", {d}),
                 &g2 = get(p + "norm2.weight", {d}), &b2 = get(p + "norm2.bias", {d}),
                 &w1 = get(p + "linear1.weight", {ff, d}), &c1 = get(p + "linear1.bias", {ff}),
                 &w2 = get(p + "linear2.weight", {d, ff}), &c2 = get(p + "linear2.bias", {d});
    layer_norm(x.data(), K, d, g1.data.data(), b1.data.data(), a.data());
    linear_t(a.data(), K, d, win.data.data(), bin.data.data(), 3 * d, y.data());
    for (long j = 0; j < h; ++j) {
      for (long t = 0; t < K; ++t)  // the cache's layout: (L, h, K, dh)
        for (long e = 0; e < dh; ++e) w.keys.push_back(y[t * 3 * d + d + j * dh + e]);
      for (long t = 0; t < K; ++t)
        for (long e = 0; e < dh; ++e) w.values.push_back(y[t * 3 * d + 2 * d + j * dh + e]);
      for (long t = 0; t < K; ++t) {  // every token attends to the valid robot tokens
        double mx = -std::numeric_limits<double>::infinity();
        for (long u = 0; u < K; ++u) {
          double dot = 0.0;
          for (long e = 0; e < dh; ++e) dot += (double)y[t * 3 * d + j * dh + e] * y[u * 3 * d + d + j * dh + e];
          s[u] = valid[u] > 0 ? (float)(dot * scale) : -std::numeric_limits<float>::infinity();
          mx = std::max(mx, (double)s[u]);
        }
        double den = 0.0;
        std::vector<double> acc(dh, 0.0);
        for (long u = 0; u < K; ++u) {
          if (!(valid[u] > 0)) continue;
          const double pe = std::exp((double)s[u] - mx);
          den += pe;
          for (long e = 0; e < dh; ++e) acc[e] += pe * y[u * 3 * d + 2 * d + j * dh + e];
        }
        for (long e = 0; e < dh; ++e) att[t * d + j * dh + e] = (float)(acc[e] / den);
      }
    }
    linear_t(att.data(), K, d, wo.data.data(), bo.data.data(), d, o.data());
    for (long i = 0; i < K * d; ++i) x[i] += o[i];
    layer_norm(x.data(), K, d, g2.data.data(), b2.data.data(), a.data());
    linear_t(a.data(), K, d, w1.data.data(), c1.data.data(), ff, f.data());
    for (float& v : f) v = (float)(0.5 * v * (1.0 + std::erf(v / std::sqrt(2.0))));
    linear_t(f.data(), K, ff, w2.data.data(), c2.data.data(), d, o.data());
    for (long i = 0; i < K * d; ++i) x[i] += o[i];
    // the kernels' layout of this layer's weights
    append(g1, w.norm1_w);
    append(b1, w.norm1_b);
    append_transposed(win, w.in_proj_w);
    append(bin, w.in_proj_b);
    append_transposed(wo, w.out_proj_w);
    append(bo, w.out_proj_b);
    append(g2, w.norm2_w);
    append(b2, w.norm2_b);
    append_transposed(w1, w.linear1_w);
    append(c1, w.linear1_b);
    append_transposed(w2, w.linear2_w);
    append(c2, w.linear2_b);
  }
  const Tensor &gn = get("encoder.norm.weight", {d}), &bn = get("encoder.norm.bias", {d});
  layer_norm(x.data(), K, d, gn.data.data(), bn.data.data(), a.data());
  for (long t = 0; t < K; ++t)
    for (long i = 0; i < d; ++i) a[t * d + i] *= valid[t];
  const Tensor &cw = get("cond.0.weight", {C, (N + 2) * d}), &cb = get("cond.0.bias", {C});
  const long cin = (N + 2) * d;
  w.cond_part.resize(C);
  for (long o2 = 0; o2 < C; ++o2) {  // the robot tokens' share: the first K*d inputs of the projection
    double acc = cb.data[o2];
    for (long i = 0; i < K * d; ++i) acc += (double)a[i] * cw.data[o2 * cin + i];
    w.cond_part[o2] = (float)acc;
  }
  w.cond_w.reserve(d * C);  // the query's share: the last d inputs, (d, C)
  for (long i = 0; i < d; ++i)
    for (long o2 = 0; o2 < C; ++o2) w.cond_w.push_back(cw.data[o2 * cin + (N + 1) * d + i]);
  for (long k = 0; k < K; ++k)
    w.key_bias.push_back(valid[k] > 0 ? 0.0f : -std::numeric_limits<float>::infinity());
  append_transposed(get("query_in.weight", {d, 9}), w.query_w);
  append(get("query_in.bias", {d}), w.query_b);
  append(gn, w.norm_w);
  append(bn, w.norm_b);
  append_transposed(get("ada.weight", {n_mod, C}), w.ada_w);
  append(get("ada.bias", {n_mod}), w.ada_b);
  append_transposed(get("x_in.weight", {W, N}), w.x_w);
  append(get("x_in.bias", {W}), w.x_b);
  for (long i = 0; i < nb; ++i) {
    const std::string p = "blocks." + std::to_string(i) + ".mlp.";
    append_transposed(get(p + "0.weight", {mlp, W}), w.mlp1_w);
    append(get(p + "0.bias", {mlp}), w.mlp1_b);
    append_transposed(get(p + "2.weight", {W, mlp}), w.mlp2_w);
    append(get(p + "2.bias", {W}), w.mlp2_b);
  }
  append_transposed(get("out.weight", {N, W}), w.out_w);
  append(get("out.bias", {N}), w.out_b);
  for (long k = 0; k < N; ++k) w.mask.push_back(k < chain.n ? 1.0f : 0.0f);
  return w;
}

}  // namespace morphik
