// Stream a recorded block file through the exported deltacl controller, hop by hop.
//
//   stream_controller <controller.pt> <blocks.dclb> [--reset-every N] [--threads T] [--no-verify]
//
// Before loading, the controller is verified against its manifest (<controller.pt>.manifest.json,
// written by python -m deltacl.export): the sha256 of the file's bytes must match, and the
// bytes that were hashed are the ones loaded. A TorchScript file is code; --no-verify skips the
// check (development only).
//
// For every tick (hop samples) it prints one line on stdout:
//
//   <tick> <raw decision> <voted gesture> <class name> <score 0> ... <score c-1>
//
// scores with 6 decimals ("-inf" for labels the model was never trained on). Until a full
// RMS window has arrived the controller has no decision: the line is "<tick> -1 -1 -".
// Lines starting with '#' are comments: the header, "# tick T: fault ..." when the controller's
// fault counter (n_faults: sample values that were NaN, Inf or beyond fault_limit, held) grows,
// and a final "# faults ..." summary. While the RMS window holds a fault the controller returns
// its safe gesture (rest by default) for both decisions; it recovers by itself.
//
// The block file format (DCLB, little-endian; examples/cpp/write_blocks.py writes it):
//   bytes  0..3   magic "DCLB"
//   bytes  4..7   uint32 n_samples
//   bytes  8..11  uint32 n_channels
//   bytes 12..15  uint32 reserved (0)
//   bytes 16..    float32 samples, row-major (n_samples, n_channels)

#include <ATen/Parallel.h>
#include <torch/script.h>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <iterator>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "stream_common.h"

namespace {

using namespace deltacl_stream;

std::vector<std::string> class_names_of(const torch::jit::Module& module) {
  std::vector<std::string> names;
  for (const auto& name : module.attr("class_names").toListRef()) names.push_back(name.toStringRef());
  return names;
}

int run(const Options& opt) {
  // 1 by default (deltacl's thread policy, deltacl/threads.py): a tick's matrices are too small
  // for a second thread, and a shared pool stalls when another process holds a core.
  at::set_num_threads(opt.threads);
  torch::jit::Module module;
  const std::string bytes = verified_controller_bytes(opt.controller, opt.verify);
  try {
    std::istringstream stream(bytes);
    module = torch::jit::load(stream);
  } catch (const c10::Error& e) {
    fail(opt.controller + ": cannot load the controller (" + e.what_without_backtrace() + ")");
  }
  module.eval();
  const int64_t hop = module.attr("hop").toInt();
  const int64_t n_channels = module.attr("n_channels").toInt();
  const double fs = module.attr("fs").toDouble();
  const std::vector<std::string> names = class_names_of(module);

  const Blocks blocks = read_blocks_for(opt, n_channels, hop);
  const int64_t n_ticks = blocks.n_samples / hop;

  std::printf("# controller %s: fs %g Hz, %lld channels, hop %lld samples, %lld ticks, classes", opt.controller.c_str(), fs,
              static_cast<long long>(n_channels), static_cast<long long>(hop), static_cast<long long>(n_ticks));
  for (const auto& name : names) std::printf(" %s", name.c_str());
  const int64_t safe = module.attr("safe_gesture").toInt();
  std::printf("\n# faults: |sample| > %g or NaN/Inf is held and counted; safe gesture %s\n", module.attr("fault_limit").toDouble(),
              names.at(static_cast<std::size_t>(safe)).c_str());
  std::printf("# tick raw gesture name scores...\n");

  torch::NoGradGuard no_grad;
  auto step = module.get_method("step");
  auto reset = module.get_method("reset");
  reset({});
  // The controller reads the block without keeping it, so a view of the file's buffer suffices.
  float* data = const_cast<float*>(blocks.samples.data());
  int64_t faults_seen = module.attr("n_faults").toInt();
  for (int64_t tick = 0; tick < n_ticks; ++tick) {
    const int64_t sample = tick * hop;
    if (opt.reset_every > 0 && sample % opt.reset_every == 0) reset({});
    at::Tensor block = torch::from_blob(data + sample * n_channels, {hop, n_channels}, at::kFloat);
    const auto out = step({block}).toTuple();
    const auto& items = out->elements();
    const int64_t faults = module.attr("n_faults").toInt();
    if (faults != faults_seen)
      std::printf("# tick %lld: fault, %lld sample values held, n_faults %lld; safe gesture %s until the window is clean\n",
                  static_cast<long long>(tick), static_cast<long long>(faults - faults_seen), static_cast<long long>(faults),
                  names.at(static_cast<std::size_t>(safe)).c_str());
    faults_seen = faults;
    print_tick(tick, items[1].toInt(), items[0].toInt(), names, items[2].toTensor());
  }
  std::printf("# faults: n_faults %lld (sample values held), n_fault_ticks %lld (ticks on the safe gesture %s)\n",
              static_cast<long long>(module.attr("n_faults").toInt()), static_cast<long long>(module.attr("n_fault_ticks").toInt()),
              names.at(static_cast<std::size_t>(safe)).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return deltacl_stream::guarded_main("stream_controller", ".pt", argc, argv, run); }
