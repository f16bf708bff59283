// Shared by stream_controller (TorchScript) and stream_aoti (AOTInductor): the command line,
// the DCLB block file, the integrity manifest check and the per-tick output line, so that both
// programs read the same files and print the same lines (the tests compare them with Python).
#pragma once

#include <ATen/ATen.h>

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

#include "sha256.h"

namespace deltacl_stream {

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

[[noreturn]] inline void fail(const std::string& message) { throw std::runtime_error(message); }

inline void usage(const char* program, const char* kind) {
  std::cerr << "usage: " << program << " <controller" << kind << "> <blocks.dclb> [--reset-every N] [--threads T] [--no-verify]\n"
            << "  --reset-every N  call reset() before the tick starting at every multiple of N samples\n"
            << "                   (N a multiple of the controller's hop; one recorded clip = one acquisition)\n"
            << "  --threads T      intra-op threads (default 1, as on the device)\n"
            << "  --no-verify      load without checking <controller" << kind << ">.manifest.json (development only:\n"
            << "                   a controller file is code)\n";
}

inline int64_t parse_count(const std::string& flag, const std::string& text) {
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

inline Options parse_args(int argc, char** argv, const char* kind) {
  Options opt;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      usage(argv[0], kind);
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
    usage(argv[0], kind);
    fail(std::string("expected two arguments: <controller") + kind + "> <blocks.dclb>");
  }
  opt.controller = positional[0];
  opt.blocks = positional[1];
  return opt;
}

inline bool host_is_little_endian() {
  const uint32_t one = 1;
  unsigned char first = 0;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

inline uint32_t read_le32(const unsigned char* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
         (static_cast<uint32_t>(p[3]) << 24);
}

inline Blocks read_blocks(const std::string& path) {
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

inline std::string read_file(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path + ": cannot open " + what);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// The value of a top-level "key": "string" or "key": number of the flat JSON manifest that
// save_controller writes (json.dumps); not a general JSON parser.
inline std::string manifest_field(const std::string& manifest, const std::string& key, const std::string& path) {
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
inline std::string verified_controller_bytes(const std::string& path, bool verify) {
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

// One line per tick; printf keeps the 6-decimal formatting identical to Python's "%.6f".
inline void print_tick(int64_t tick, int64_t raw, int64_t gesture, const std::vector<std::string>& names, const at::Tensor& scores) {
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

// The block file, checked against the controller: same channel count, resets on tick boundaries.
inline Blocks read_blocks_for(const Options& opt, int64_t n_channels, int64_t hop) {
  Blocks blocks = read_blocks(opt.blocks);
  if (blocks.n_channels != n_channels)
    fail(opt.blocks + ": the block file has " + std::to_string(blocks.n_channels) + " channels but the controller " + opt.controller +
         " was built for " + std::to_string(n_channels) + " channels");
  if (opt.reset_every % hop != 0)
    fail("--reset-every " + std::to_string(opt.reset_every) + " is not a multiple of the controller's hop (" + std::to_string(hop) +
         " samples)");
  if (blocks.n_samples % hop != 0)
    std::fprintf(stderr, "warning: the last %lld samples do not fill a hop of %lld samples and are ignored\n",
                 static_cast<long long>(blocks.n_samples % hop), static_cast<long long>(hop));
  return blocks;
}

// main() of both programs: parse, run, and turn any error into one "<program>: error:" line (exit 1).
template <typename Run>
int guarded_main(const char* program, const char* kind, int argc, char** argv, Run run) {
  try {
    return run(parse_args(argc, argv, kind));
  } catch (const c10::Error& e) {
    std::fflush(stdout);
    std::cerr << program << ": error: " << e.what_without_backtrace() << "\n";
  } catch (const std::exception& e) {
    std::fflush(stdout);
    std::cerr << program << ": error: " << e.what() << "\n";
  }
  return 1;
}

}  // namespace deltacl_stream
