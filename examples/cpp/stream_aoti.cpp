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

#include "sha256.h"

namespace {

constexpr char kMagic[4] = {'D', 'C', 'L', 'B'};
constexpr std::size_t kHeaderBytes = 16;

struct Options {
  std::string controller;
  std::string blocks;
  int64_t reset_every = 0;  // samples; 0 = never
  int threads = 1;
  bool verify = true;
};

struct Blocks {
  int64_t n_samples = 0;
  int64_t n_channels = 0;
  std::vector<float> samples;  // row-major (n_samples, n_channels)
};

[[noreturn]] void fail(const std::string& message) { throw std::runtime_error(message); }

void usage(const char* program) {
  std::cerr << "usage: " << program << " <controller.pt2> <blocks.dclb> [--reset-every N] [--threads T] [--no-verify]\n"
            << "  --reset-every N  call reset() before the tick starting at every multiple of N samples\n"
            << "                   (N a multiple of the controller's hop; one recorded clip = one acquisition)\n"
            << "  --threads T      intra-op threads (default 1, as on the device)\n"
            << "  --no-verify      load without checking <controller.pt2>.manifest.json (development only:\n"
            << "                   a controller file is code)\n";
}

int64_t parse_count(const std::string& flag, const std::string& text) {
  std::size_t used = 0;
  long long value = -1;
  try {
    value = std::stoll(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || value < 0) fail(flag + ": expected a non-negative integer, got '" + text + "'");
  return value;
}

Options parse_args(int argc, char** argv) {
  Options opt;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      usage(argv[0]);
      std::exit(0);
    } else if (arg == "--no-verify") {
      opt.verify = false;
    } else if (arg == "--reset-every" || arg == "--threads") {
      if (i + 1 >= argc) fail(arg + ": missing value");
      int64_t value = parse_count(arg, argv[++i]);
      if (arg == "--reset-every") {
        opt.reset_every = value;
      } else {
        if (value < 1) fail("--threads: expected at least 1");
        opt.threads = static_cast<int>(value);
      }
    } else if (!arg.empty() && arg[0] == '-') {
      fail("unknown option " + arg);
    } else {
      positional.push_back(arg);
    }
  }
  if (positional.size() != 2) {
    usage(argv[0]);
    fail("expected two arguments: <controller.pt2> <blocks.dclb>");
  }
  opt.controller = positional[0];
  opt.blocks = positional[1];
  return opt;
}

bool host_is_little_endian() {
  const uint32_t one = 1;
  unsigned char first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

uint32_t read_le32(const unsigned char* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
         (static_cast<uint32_t>(p[3]) << 24);
}

Blocks read_blocks(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) fail(path + ": cannot open the block file");
  const auto size = static_cast<std::size_t>(in.tellg());
  in.seekg(0);
  unsigned char header[kHeaderBytes];
  if (size < kHeaderBytes || !in.read(reinterpret_cast<char*>(header), kHeaderBytes))
    fail(path + ": too short for a DCLB block file (16-byte header)");
  if (std::memcmp(header, kMagic, 4) != 0) fail(path + ": not a DCLB block file (bad magic; write it with examples/cpp/write_blocks.py)");
  Blocks blocks;
  blocks.n_samples = read_le32(header + 4);
  blocks.n_channels = read_le32(header + 8);
  const std::size_t expected = kHeaderBytes + sizeof(float) * static_cast<std::size_t>(blocks.n_samples * blocks.n_channels);
  if (size != expected)
    fail(path + ": header says " + std::to_string(blocks.n_samples) + " samples x " + std::to_string(blocks.n_channels) +
         " channels (" + std::to_string(expected) + " bytes) but the file has " + std::to_string(size) + " bytes");
  if (!host_is_little_endian()) fail("this program reads little-endian float32 and the host is big-endian");
  blocks.samples.resize(static_cast<std::size_t>(blocks.n_samples * blocks.n_channels));
  if (!in.read(reinterpret_cast<char*>(blocks.samples.data()), static_cast<std::streamsize>(size - kHeaderBytes)))
    fail(path + ": could not read the samples");
  return blocks;
}

std::string read_file(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path + ": cannot open " + what);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// The value of a top-level "key": "string" or "key": number of the flat JSON manifest that
// save_controller writes (json.dumps); not a general JSON parser.
std::string manifest_field(const std::string& manifest, const std::string& key, const std::string& path) {
  const std::string quoted = "\"" + key + "\"";
  std::size_t at = manifest.find(quoted);
  if (at == std::string::npos) fail(path + ": the manifest has no field '" + key + "'");
  at = manifest.find_first_not_of(" \t\r\n", at + quoted.size());
  if (at == std::string::npos || manifest[at] != ':') fail(path + ": field '" + key + "' is not a JSON key");
  at = manifest.find_first_not_of(" \t\r\n", at + 1);
  if (at == std::string::npos) fail(path + ": field '" + key + "' has no value");
  if (manifest[at] == '"') {
    const std::size_t end = manifest.find('"', at + 1);
    if (end == std::string::npos) fail(path + ": field '" + key + "' is an unterminated string");
    return manifest.substr(at + 1, end - at - 1);
  }
  const std::size_t end = manifest.find_first_of(",}\r\n", at);
  return manifest.substr(at, end == std::string::npos ? std::string::npos : end - at);
}

// The controller's bytes, checked against its manifest unless verify is false.
std::string verified_controller_bytes(const std::string& path, bool verify) {
  const std::string bytes = read_file(path, "the controller");
  if (!verify) {
    std::fprintf(stderr, "warning: %s loaded WITHOUT verifying its manifest (--no-verify): a controller file is code\n", path.c_str());
    return bytes;
  }
  const std::string manifest_path = path + ".manifest.json";
  std::ifstream probe(manifest_path);
  if (!probe)
    fail(manifest_path + ": the manifest written beside the controller by python -m deltacl.export is missing (--no-verify only for development)");
  const std::string manifest = read_file(manifest_path, "the manifest");
  const std::string expected = manifest_field(manifest, "sha256", manifest_path);
  const std::string size = manifest_field(manifest, "size_bytes", manifest_path);
  sha256::Hasher hasher;
  hasher.update(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size());
  const std::string digest = hasher.hex();
  if (digest != expected || size != std::to_string(bytes.size()))
    fail(path + ": sha256 " + digest + " (" + std::to_string(bytes.size()) + " bytes) does not match its manifest (" + expected + ", " + size +
         " bytes): the file changed after export; load only a controller from a trusted source");
  std::printf("# manifest ok: sha256 %s\n", digest.c_str());
  return bytes;
}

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

// One line per tick; printf keeps the 6-decimal formatting identical to Python's "%.6f".
void print_tick(int64_t tick, int64_t raw, int64_t gesture, const std::vector<std::string>& names, const at::Tensor& scores) {
  if (raw < 0) {
    std::printf("%lld -1 -1 -\n", static_cast<long long>(tick));
    return;
  }
  const at::Tensor s = scores.to(at::kDouble).contiguous();
  const double* values = s.data_ptr<double>();
  const std::string& name = gesture >= 0 && gesture < static_cast<int64_t>(names.size()) ? names[gesture] : "?";
  std::printf("%lld %lld %lld %s", static_cast<long long>(tick), static_cast<long long>(raw), static_cast<long long>(gesture), name.c_str());
  for (int64_t k = 0; k < s.numel(); ++k) std::printf(" %.6f", values[k]);
  std::printf("\n");
}

int run(const Options& opt) {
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

  const Blocks blocks = read_blocks(opt.blocks);
  if (blocks.n_channels != n_channels)
    fail(opt.blocks + ": the block file has " + std::to_string(blocks.n_channels) + " channels but the controller " + opt.controller +
         " was built for " + std::to_string(n_channels) + " channels");
  if (opt.reset_every % hop != 0)
    fail("--reset-every " + std::to_string(opt.reset_every) + " is not a multiple of the controller's hop (" + std::to_string(hop) +
         " samples)");
  const int64_t n_ticks = blocks.n_samples / hop;
  if (blocks.n_samples % hop != 0)
    std::fprintf(stderr, "warning: the last %lld samples do not fill a hop of %lld samples and are ignored\n",
                 static_cast<long long>(blocks.n_samples % hop), static_cast<long long>(hop));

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

int main(int argc, char** argv) {
  try {
    return run(parse_args(argc, argv));
  } catch (const c10::Error& e) {
    std::fflush(stdout);
    std::cerr << "stream_aoti: error: " << e.what_without_backtrace() << "\n";
  } catch (const std::exception& e) {
    std::fflush(stdout);
    std::cerr << "stream_aoti: error: " << e.what() << "\n";
  }
  return 1;
}
