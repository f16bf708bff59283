// Stream a recorded block file through the exported deltacl controller, hop by hop.
//
//   stream_controller <controller.pt> <blocks.dclb> [--reset-every N] [--threads T]
//
// For every tick (hop samples) it prints one line on stdout:
//
//   <tick> <raw decision> <voted gesture> <class name> <score 0> ... <score c-1>
//
// scores with 6 decimals ("-inf" for labels the model was never trained on). Until a full
// RMS window has arrived the controller has no decision: the line is "<tick> -1 -1 -".
// Lines starting with '#' are comments (the header line).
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
#include <stdexcept>
#include <string>
#include <vector>

namespace {

constexpr char kMagic[4] = {'D', 'C', 'L', 'B'};
constexpr std::size_t kHeaderBytes = 16;

struct Options {
  std::string controller;
  std::string blocks;
  int64_t reset_every = 0;  // samples; 0 = never
  int threads = 1;
};

struct Blocks {
  int64_t n_samples = 0;
  int64_t n_channels = 0;
  std::vector<float> samples;  // row-major (n_samples, n_channels)
};

[[noreturn]] void fail(const std::string& message) { throw std::runtime_error(message); }

void usage(const char* program) {
  std::cerr << "usage: " << program << " <controller.pt> <blocks.dclb> [--reset-every N] [--threads T]\n"
            << "  --reset-every N  call reset() before the tick starting at every multiple of N samples\n"
            << "                   (N a multiple of the controller's hop; one recorded clip = one acquisition)\n"
            << "  --threads T      intra-op threads (default 1, as on the device)\n";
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
    fail("expected two arguments: <controller.pt> <blocks.dclb>");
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

std::vector<std::string> class_names_of(const torch::jit::Module& module) {
  std::vector<std::string> names;
  for (const auto& name : module.attr("class_names").toListRef()) names.push_back(name.toStringRef());
  return names;
}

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
  torch::jit::Module module;
  try {
    module = torch::jit::load(opt.controller);
  } catch (const c10::Error& e) {
    fail(opt.controller + ": cannot load the controller (" + e.what_without_backtrace() + ")");
  }
  module.eval();
  const int64_t hop = module.attr("hop").toInt();
  const int64_t n_channels = module.attr("n_channels").toInt();
  const double fs = module.attr("fs").toDouble();
  const std::vector<std::string> names = class_names_of(module);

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

  std::printf("# controller %s: fs %g Hz, %lld channels, hop %lld samples, %lld ticks, classes", opt.controller.c_str(), fs,
              static_cast<long long>(n_channels), static_cast<long long>(hop), static_cast<long long>(n_ticks));
  for (const auto& name : names) std::printf(" %s", name.c_str());
  std::printf("\n# tick raw gesture name scores...\n");

  torch::NoGradGuard no_grad;
  auto step = module.get_method("step");
  auto reset = module.get_method("reset");
  reset({});
  // The controller reads the block without keeping it, so a view of the file's buffer suffices.
  float* data = const_cast<float*>(blocks.samples.data());
  for (int64_t tick = 0; tick < n_ticks; ++tick) {
    const int64_t sample = tick * hop;
    if (opt.reset_every > 0 && sample % opt.reset_every == 0) reset({});
    at::Tensor block = torch::from_blob(data + sample * n_channels, {hop, n_channels}, at::kFloat);
    const auto out = step({block}).toTuple();
    const auto& items = out->elements();
    print_tick(tick, items[1].toInt(), items[0].toInt(), names, items[2].toTensor());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(parse_args(argc, argv));
  } catch (const c10::Error& e) {
    std::fflush(stdout);
    std::cerr << "stream_controller: error: " << e.what_without_backtrace() << "\n";
  } catch (const std::exception& e) {
    std::fflush(stdout);
    std::cerr << "stream_controller: error: " << e.what() << "\n";
  }
  return 1;
}
