// The one-step prior's weights as C++ reads them, and the robot encoding computed from them once per Solver.
//
// File format (docs/WEIGHTS.md): safetensors. An 8-byte little-endian header size N, N bytes of UTF-8 JSON, then
// the tensor bytes. The JSON maps each tensor name (torch's state-dict key, e.g. "encoder.layers.0.linear1.weight",
// torch's (out, in) layout) to {"dtype": "F16" | "F32", "shape": [...], "data_offsets": [begin, end]} (offsets into
// the bytes after the header, little-endian, row-major), and "__metadata__" to string entries: "format":
// "morphik-onestep", "format_version": "1", and "model_config": the network's OneStepConfig as a JSON object in a
// string. python/morphik/weights.py writes it (models/<name>.safetensors beside the .pt; Solver.finetune(save=...)).
#pragma once
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "morphik/chain.hpp"
#include "morphik/onestep.hpp"

namespace morphik {

// The sizes of a one-step network (python/morphik/onestep.py, OneStepConfig).
struct OneStepConfig {
  int d_model = 0, n_layers = 0, n_heads = 0, ff_mult = 0, cond_dim = 0, head_width = 0, head_blocks = 0,
      head_mlp_mult = 0, n_max = 0;
};

struct Tensor {
  std::vector<long> shape;
  std::vector<float> data;  // row-major, float32 (F16 entries converted exactly)
};

// A one-step network's weights by torch name, checked against its config.
struct OneStepModel {
  OneStepConfig config;
  std::map<std::string, Tensor> tensors;
  std::string source;  // the file read, for messages

  // The tensor `name`, which must have `shape`; CheckpointError otherwise.
  const Tensor& get(const std::string& name, const std::vector<long>& shape) const;
};

// Reads a weights file; CheckpointError when it is missing, unreadable, not a one-step model, or a tensor is
// missing, of another shape, or not finite.
OneStepModel load_weights(const std::string& path);
// The same from the file's bytes in memory (the Python bindings hand a network over this way).
OneStepModel parse_weights(const char* data, std::size_t size, const std::string& source);

// The shipped prior's weights file, found relative to the installed morphik library (<libdir>/../models/ or
// <libdir>/../share/morphik/models/); CheckpointError when it is not there.
std::string default_weights_path();
constexpr const char* kDefaultModel = "morphik-cpu-fast";

// The forward pass's weights for one robot: the network's matrices re-laid (in, out) for the kernels, and the robot
// encoding (OneStepIK.robot_cache): the joint and TCP tokens of the canonical chain, the masked self-attention
// layers among them (their keys and values cached per layer), the final norm and the robot's share of the
// conditioning projection. float32, as the torch model computes it. The chain must have 1 to n_max joints.
OneStepWeights encode_robot(const OneStepModel& model, const Chain& canonical);

}  // namespace morphik
