// Stream a recorded block file through the AOTInductor-compiled deltacl controller, hop by hop.
//
//   stream_aoti <controller.pt2> <blocks.dclb> [--reset-every N] [--threads T] [--no-verify]
//
// The same program as stream_controller (same block file, same output lines, same manifest
// check), for a package written by python -m deltacl.export --format aoti: its model "step"
// is loaded with torch::inductor::AOTIModelPackageLoader, no TorchScript, no Python. The
// package's compiled step keeps its state (filter, RMS blocks, votes, fault counters) inside the
// loaded model; each call is
//
//   step(block (hop, channels) float32, reset () bool) -> (gesture, raw, scores, n_faults, n_fault_ticks)
//
// with reset = true on the tick that starts a new acquisition (Controller.reset() before it).
// fs, channels, hop, class names, safe gesture and fault limit come from the package's metadata
// (loader.get_metadata(), keys "deltacl.*") and must agree with the manifest.
//
// Before loading, the package's sha256 must match <controller.pt2>.manifest.json; the bytes that
// were hashed are copied to a private temporary file, and that file is what the loader opens.
// A package is compiled code (a shared object); --no-verify skips the check (development only).
//
// Output: one line per tick on stdout, exactly as stream_controller:
//
//   <tick> <raw decision> <voted gesture> <class name> <score 0> ... <score c-1>
//
// "<tick> -1 -1 -" until a full RMS window has arrived, '#' comment lines for the header,
// "# tick T: fault ..." when n_faults grows, and a final "# faults ..." summary.
//
// The block file format (DCLB) is the one stream_controller reads (examples/cpp/write_blocks.py).

#include <ATen/Parallel.h>
#include <torch/torch.h>
#include <torch/csrc/inductor/aoti_package/model_package_loader.h>

#include <unistd.h>

#include <cstdint>
#include <cstdlib>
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

std::string metadata_value(const std::unordered_map<std::string, std::string>& metadata, const std::string& key,
                           const std::string& path) {
  const auto it = metadata.find(key);
  if (it == metadata.end())
    fail(path + ": not a deltacl AOTInductor controller (no metadata '" + key + "'; write it with python -m deltacl.export --format aoti)");
  return it->second;
}

std::vector<std::string> split_names(const std::string& joined) {
  std::vector<std::string> names;
  std::stringstream stream(joined);
  std::string name;
  while (std::getline(stream, name, ',')) names.push_back(name);
  return names;
}

// The verified bytes in a private temporary file (the loader opens a path), removed on exit.
struct TempPackage {
  std::string path;
  explicit TempPackage(const std::string& bytes) {
    const char* dir = std::getenv("TMPDIR");
    std::string pattern = std::string(dir && *dir ? dir : "/tmp") + "/deltacl_aoti_XXXXXX";
    std::vector<char> name(pattern.begin(), pattern.end());
    name.push_back('\0');
    const int fd = mkstemp(name.data());
    if (fd < 0) fail("cannot create a temporary file for the package in " + pattern);
    path = name.data();
    std::size_t written = 0;
    while (written < bytes.size()) {
      const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
      if (n <= 0) {
        ::close(fd);
        fail(path + ": cannot write the temporary package");
      }
      written += static_cast<std::size_t>(n);
    }
    ::close(fd);
  }
  ~TempPackage() { std::remove(path.c_str()); }
};

int run(const Options& opt) {
  // 1 by default (deltacl's thread policy, deltacl/threads.py): a tick's matrices are too small
  // for a second thread, and a shared pool stalls when another process holds a core.
  at::set_num_threads(opt.threads);
  const std::string bytes = verified_controller_bytes(opt.controller, opt.verify);
  const TempPackage package(bytes);
  std::unique_ptr<torch::inductor::AOTIModelPackageLoader> loader;
  try {
    loader = std::make_unique<torch::inductor::AOTIModelPackageLoader>(package.path, "step");
  } catch (const c10::Error& e) {
    fail(opt.controller + ": cannot load the AOTInductor package's model 'step' (" + e.what_without_backtrace() + ")");
  }
  const auto metadata = loader->get_metadata();
  const int64_t hop = std::stoll(metadata_value(metadata, "deltacl.hop", opt.controller));
  const int64_t n_channels = std::stoll(metadata_value(metadata, "deltacl.n_channels", opt.controller));
  const double fs = std::stod(metadata_value(metadata, "deltacl.fs", opt.controller));
  const std::vector<std::string> names = split_names(metadata_value(metadata, "deltacl.class_names", opt.controller));
  const int64_t safe = std::stoll(metadata_value(metadata, "deltacl.safe_gesture", opt.controller));
  const double fault_limit = std::stod(metadata_value(metadata, "deltacl.fault_limit", opt.controller));
  if (opt.verify) {  // the compiled package and its manifest describe the same setup
    const std::string manifest_path = opt.controller + ".manifest.json";
    const std::string manifest = read_file(manifest_path, "the manifest");
    if (std::stod(manifest_field(manifest, "fs", manifest_path)) != fs ||
        std::stoll(manifest_field(manifest, "n_channels", manifest_path)) != n_channels ||
        manifest_field(manifest, "export_format", manifest_path) != "aoti")
      fail(opt.controller + ": the package's metadata (fs, n_channels, format) does not match its manifest " + manifest_path);
  }

  const Blocks blocks = read_blocks_for(opt, n_channels, hop);
  const int64_t n_ticks = blocks.n_samples / hop;

  std::printf("# controller %s (aoti): fs %g Hz, %lld channels, hop %lld samples, %lld ticks, classes", opt.controller.c_str(), fs,
              static_cast<long long>(n_channels), static_cast<long long>(hop), static_cast<long long>(n_ticks));
  for (const auto& name : names) std::printf(" %s", name.c_str());
  std::printf("\n# faults: |sample| > %g or NaN/Inf is held and counted; safe gesture %s\n", fault_limit,
              names.at(static_cast<std::size_t>(safe)).c_str());
  std::printf("# tick raw gesture name scores...\n");

  torch::NoGradGuard no_grad;
  const at::Tensor reset_yes = torch::tensor(true);
  const at::Tensor reset_no = torch::tensor(false);
  float* data = const_cast<float*>(blocks.samples.data());
  int64_t faults_seen = 0;
  int64_t fault_ticks = 0;
  for (int64_t tick = 0; tick < n_ticks; ++tick) {
    const int64_t sample = tick * hop;
    // a freshly loaded step starts as after reset(); --reset-every resets at every multiple
    const bool reset = tick == 0 || (opt.reset_every > 0 && sample % opt.reset_every == 0);
    at::Tensor block = torch::from_blob(data + sample * n_channels, {hop, n_channels}, at::kFloat);
    const std::vector<at::Tensor> out = loader->run({block, reset ? reset_yes : reset_no});
    const int64_t faults = out[3].item<int64_t>();
    fault_ticks = out[4].item<int64_t>();
    if (faults != faults_seen)
      std::printf("# tick %lld: fault, %lld sample values held, n_faults %lld; safe gesture %s until the window is clean\n",
                  static_cast<long long>(tick), static_cast<long long>(faults - faults_seen), static_cast<long long>(faults),
                  names.at(static_cast<std::size_t>(safe)).c_str());
    faults_seen = faults;
    print_tick(tick, out[1].item<int64_t>(), out[0].item<int64_t>(), names, out[2]);
  }
  std::printf("# faults: n_faults %lld (sample values held), n_fault_ticks %lld (ticks on the safe gesture %s)\n",
              static_cast<long long>(faults_seen), static_cast<long long>(fault_ticks), names.at(static_cast<std::size_t>(safe)).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return deltacl_stream::guarded_main("stream_aoti", ".pt2", argc, argv, run); }
