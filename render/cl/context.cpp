// Device enumeration and choice, context/queue creation, and the start-up build of every program
// (kernels/common.cl prepended to each kernels/<name>.cl). Build failures carry the kernel file, the
// build options and every device's build log.
#include "render/cl/context.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <utility>

#include "kernels_embedded.h"

namespace clshade {
namespace {

// Build options of every program (docs/recipe.md: correctly rounded divide/sqrt, no fast math;
// FP_CONTRACT OFF is a pragma in each file).
constexpr const char* kBuildOptions = "-cl-std=CL1.2 -cl-fp32-correctly-rounded-divide-sqrt";

// Programs in build order: the file named first is the program (named in errors); common.cl is
// prepended to each, and the helper files listed after the name come before it. `deferrable`
// names every kernel of a program that ClOptions::defer_programs builds on first use: those that a
// plain render does not launch (gouraud vertex shading, samples, the split path, relighting).
struct ProgramFiles {
  const char* file;
  std::vector<const char*> helpers;
  std::vector<const char*> deferrable = {};
};
const ProgramFiles kPrograms[] = {{"layout.cl", {}},
                                  {"transform.cl", {}},
                                  {"setup.cl", {}},
                                  {"bin.cl", {}},
                                  {"raster.cl", {"lighting.cl", "texture.cl"}},
                                  {"samples.cl",
                                   {"lighting.cl", "texture.cl", "raster_helpers_only.cl", "raster.cl"},
                                   {"raster_shade_samples"}},
                                  {"shade.cl", {"lighting.cl"}, {"shade_gbuffer", "shade_vertices"}},
                                  {"pack.cl", {}}};

// ---- Program-binary cache (ClOptions::binary_cache_dir) ------------------------------------------
// File: magic, the 64-bit key, the binary's size and FNV-1a checksum, the binary. The key covers
// every source string, the build options and the device, platform and driver versions, so a new
// kernel or driver misses; a damaged or truncated file fails the checks and is rebuilt.

constexpr char kBinaryMagic[16] = {'c', 'l', 's', 'h', 'a', 'd', 'e', '-', 'c', 'l', 'b', 'i', 'n', '-', '1', '\n'};

struct Fnv {
  std::uint64_t h = 14695981039346656037ull;
  void add(const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  }
  void add(const std::string& s) {
    const std::uint64_t n = s.size();
    add(&n, sizeof n);  // lengths too, so that concatenations cannot collide
    add(s.data(), s.size());
  }
};

std::uint64_t program_key(const std::vector<std::string>& sources, const std::string& options, const ClDevice& d) {
  Fnv f;
  for (const auto& s : sources) f.add(s);
  f.add(options);
  f.add(d.name);
  f.add(d.device.getInfo<CL_DEVICE_VENDOR>());
  f.add(d.device.getInfo<CL_DEVICE_VERSION>());
  f.add(d.device.getInfo<CL_DRIVER_VERSION>());
  f.add(cl::Platform(d.device.getInfo<CL_DEVICE_PLATFORM>()).getInfo<CL_PLATFORM_VERSION>());
  return f.h;
}

std::string cache_path(const std::string& dir, const char* file, std::uint64_t key) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(key));
  return dir + "/" + file + "-" + hex + ".bin";
}

// The cached binary for `key`, or empty when there is none or it fails a check.
std::vector<unsigned char> read_cached_binary(const std::string& path, std::uint64_t key) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return {};
  char magic[sizeof kBinaryMagic];
  std::uint64_t k = 0, size = 0, sum = 0;
  in.read(magic, sizeof magic);
  in.read(reinterpret_cast<char*>(&k), sizeof k);
  in.read(reinterpret_cast<char*>(&size), sizeof size);
  in.read(reinterpret_cast<char*>(&sum), sizeof sum);
  if (!in || std::memcmp(magic, kBinaryMagic, sizeof magic) != 0 || k != key || size == 0 || size > (1ull << 30))
    return {};
  std::vector<unsigned char> bin(static_cast<std::size_t>(size));
  in.read(reinterpret_cast<char*>(bin.data()), std::streamsize(bin.size()));
  if (!in || in.peek() != std::char_traits<char>::eof()) return {};
  Fnv f;
  f.add(bin.data(), bin.size());
  if (f.h != sum) return {};
  return bin;
}

// Writes through a temporary file and a rename, so that a reader never sees half a file and
// concurrent writers (two workers starting at once) each replace it whole. Failures are ignored:
// the cache only saves time.
void write_cached_binary(const std::string& dir, const std::string& path, std::uint64_t key,
                         const std::vector<unsigned char>& bin) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  std::random_device rd;
  const std::string tmp = path + ".tmp" + std::to_string(rd());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return;
    Fnv f;
    f.add(bin.data(), bin.size());
    const std::uint64_t size = bin.size(), sum = f.h;
    out.write(kBinaryMagic, sizeof kBinaryMagic);
    out.write(reinterpret_cast<const char*>(&key), sizeof key);
    out.write(reinterpret_cast<const char*>(&size), sizeof size);
    out.write(reinterpret_cast<const char*>(&sum), sizeof sum);
    out.write(reinterpret_cast<const char*>(bin.data()), std::streamsize(bin.size()));
    out.close();
    if (!out) {
      std::filesystem::remove(tmp, ec);
      return;
    }
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) std::filesystem::remove(tmp, ec);
}

// A program's entries other than `keep` beyond the newest kOtherEntriesKept are removed after each
// write, so that kernel or driver updates do not pile up binaries (a few MB a version); a read
// refreshes an entry's time, so an entry in use (another device's) stays among the newest.
constexpr std::size_t kOtherEntriesKept = 3;

void prune_cached_binaries(const std::string& dir, const char* file, const std::string& keep) {
  namespace fs = std::filesystem;
  const std::string prefix = std::string(file) + "-";
  std::vector<std::pair<fs::file_time_type, fs::path>> others;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    const bool entry = name.size() == prefix.size() + 16 + 4 && name.compare(0, prefix.size(), prefix) == 0 &&
                       name.compare(name.size() - 4, 4, ".bin") == 0;
    if (!entry || it->path().string() == keep) continue;
    std::error_code tec;
    const auto t = fs::last_write_time(it->path(), tec);
    if (!tec) others.emplace_back(t, it->path());
  }
  if (others.size() <= kOtherEntriesKept) return;
  std::sort(others.begin(), others.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  for (std::size_t i = kOtherEntriesKept; i < others.size(); ++i) fs::remove(others[i].second, ec);
}

const char* cl_error_name(cl_int code) {
  switch (code) {
    case CL_DEVICE_NOT_FOUND: return "CL_DEVICE_NOT_FOUND";
    case CL_DEVICE_NOT_AVAILABLE: return "CL_DEVICE_NOT_AVAILABLE";
    case CL_MEM_OBJECT_ALLOCATION_FAILURE: return "CL_MEM_OBJECT_ALLOCATION_FAILURE";
    case CL_OUT_OF_RESOURCES: return "CL_OUT_OF_RESOURCES";
    case CL_OUT_OF_HOST_MEMORY: return "CL_OUT_OF_HOST_MEMORY";
    case CL_BUILD_PROGRAM_FAILURE: return "CL_BUILD_PROGRAM_FAILURE";
    case CL_INVALID_VALUE: return "CL_INVALID_VALUE";
    case CL_INVALID_BUFFER_SIZE: return "CL_INVALID_BUFFER_SIZE";
    case CL_INVALID_BUILD_OPTIONS: return "CL_INVALID_BUILD_OPTIONS";
    case CL_INVALID_KERNEL_ARGS: return "CL_INVALID_KERNEL_ARGS";
    case CL_INVALID_WORK_GROUP_SIZE: return "CL_INVALID_WORK_GROUP_SIZE";
    case CL_INVALID_WORK_ITEM_SIZE: return "CL_INVALID_WORK_ITEM_SIZE";
    case CL_INVALID_GLOBAL_WORK_SIZE: return "CL_INVALID_GLOBAL_WORK_SIZE";
    case CL_INVALID_ARG_INDEX: return "CL_INVALID_ARG_INDEX";
    case CL_INVALID_ARG_VALUE: return "CL_INVALID_ARG_VALUE";
    case CL_INVALID_ARG_SIZE: return "CL_INVALID_ARG_SIZE";
    case CL_INVALID_MEM_OBJECT: return "CL_INVALID_MEM_OBJECT";
    case CL_INVALID_OPERATION: return "CL_INVALID_OPERATION";
    case -1001: return "CL_PLATFORM_NOT_FOUND_KHR";
    default: return "unknown";
  }
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

std::string describe(const ClDevice& d) {
  return std::to_string(d.platform_index) + ":" + std::to_string(d.device_index) + " " + d.name + " (" +
         d.platform_name + ")";
}

std::string device_list_text() {
  std::string out;
  for (const auto& d : enumerate_cl_devices()) out += "\n  " + describe(d);
  return out.empty() ? std::string("\n  (no OpenCL device found)") : out;
}

// Source text of kernels/<file>: embedded, or read from `dir` (ClOptions::kernel_dir) when set.
std::string kernel_source(const std::string& dir, const std::string& file) {
  if (!dir.empty()) {
    std::string path = dir + "/" + file;
    std::ifstream in(path, std::ios::binary);
    if (!in) throw ClError("clshade: the kernel directory is set (CLSHADE_KERNEL_DIR) but " + path + " cannot be read");
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  for (const auto& k : kEmbeddedKernels)
    if (file == k.name) return k.source;
  throw ClError("clshade: kernel file " + file + " is not embedded in this build");
}

// Checks what the recipe needs from a device: OpenCL C 1.2 and correctly rounded fp32 divide/sqrt.
void check_device(const ClDevice& d) {
  std::string cver = d.device.getInfo<CL_DEVICE_OPENCL_C_VERSION>();  // "OpenCL C 1.2 ..."
  int major = 0, minor = 0;
  if (std::sscanf(cver.c_str(), "OpenCL C %d.%d", &major, &minor) != 2 || major * 10 + minor < 12)
    throw ClError("clshade: OpenCL device " + describe(d) + " reports '" + cver + "'; OpenCL C 1.2 is required");
  cl_device_fp_config fp = d.device.getInfo<CL_DEVICE_SINGLE_FP_CONFIG>();
  if ((fp & CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT) == 0)
    throw ClError("clshade: OpenCL device " + describe(d) +
                  " lacks correctly rounded fp32 divide/sqrt, which identical coverage needs (docs/recipe.md)");
}

}  // namespace

std::string cl_error_message(const cl::Error& e) {
  return "OpenCL error " + std::to_string(e.err()) + " (" + cl_error_name(e.err()) + ") in " + e.what();
}

std::vector<ClDevice> enumerate_cl_devices() {
  std::vector<ClDevice> out;
  std::vector<cl::Platform> platforms;
  try {
    cl::Platform::get(&platforms);
  } catch (const cl::Error&) {
    return out;  // no ICD / no platform
  }
  for (std::size_t p = 0; p < platforms.size(); ++p) {
    std::vector<cl::Device> devices;
    std::string pname;
    try {
      pname = platforms[p].getInfo<CL_PLATFORM_NAME>();
      platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &devices);
    } catch (const cl::Error&) {
      continue;  // a platform without devices
    }
    for (std::size_t d = 0; d < devices.size(); ++d) {
      ClDevice cd;
      cd.device = devices[d];
      cd.platform_index = int(p);
      cd.device_index = int(d);
      cd.platform_name = pname;
      try {
        cd.name = devices[d].getInfo<CL_DEVICE_NAME>();
        cl_device_type t = devices[d].getInfo<CL_DEVICE_TYPE>();
        cd.is_gpu = (t & CL_DEVICE_TYPE_GPU) != 0;
        cd.is_cpu = (t & CL_DEVICE_TYPE_CPU) != 0;
      } catch (const cl::Error&) {
        continue;
      }
      out.push_back(cd);
    }
  }
  return out;
}

ClDevice choose_cl_device(const std::string& spec) {
  std::vector<ClDevice> all = enumerate_cl_devices();
  if (all.empty())
    throw ClError("clshade: no OpenCL platform or device found (is an ICD such as pocl-opencl-icd installed?)");
  if (spec.empty()) {
    for (const auto& d : all)
      if (d.is_gpu) return d;
    return all.front();
  }
  int p = -1, d = -1;
  char tail = 0;
  if (std::sscanf(spec.c_str(), "%d:%d%c", &p, &d, &tail) == 2) {
    for (const auto& c : all)
      if (c.platform_index == p && c.device_index == d) return c;
    throw ClError("clshade: OpenCL device '" + spec + "' does not exist; devices:" + device_list_text());
  }
  const std::string want = lower(spec);
  for (const auto& c : all)
    if (lower(c.name).find(want) != std::string::npos) return c;
  throw ClError("clshade: no OpenCL device name contains '" + spec + "'; devices:" + device_list_text());
}

ClContext::ClContext(const ClOptions& options) : build_options_(kBuildOptions) {
  device_ = choose_cl_device(options.device);
  check_device(device_);
  try {
    context_ = cl::Context(device_.device);
    queue_ = cl::CommandQueue(context_, device_.device, CL_QUEUE_PROFILING_ENABLE);
  } catch (const cl::Error& e) {
    throw ClError("clshade: cannot create an OpenCL context on " + describe(device_) + ": " + cl_error_message(e));
  }
  options_ = options;
  common_ = kernel_source(options.kernel_dir, "common.cl");
  auto t0 = std::chrono::steady_clock::now();
  programs_.resize(std::size(kPrograms));
  for (std::size_t i = 0; i < std::size(kPrograms); ++i)
    if (!options.defer_programs || kPrograms[i].deferrable.empty()) build_program(i);
  build_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  if (options.verbose) {
    std::size_t built = 0;
    std::string deferred;
    for (std::size_t i = 0; i < programs_.size(); ++i)
      if (programs_[i]()) ++built;
      else deferred += std::string(deferred.empty() ? "; " : ", ") + kPrograms[i].file;
    if (!deferred.empty()) deferred += " on first use";
    std::fprintf(stderr, "clshade: OpenCL device %s, %s; %zu kernels built in %.0f ms (options %s; %d of %zu programs "
                 "from the binary cache%s)\n",
                 describe(device_).c_str(), device_.device.getInfo<CL_DEVICE_VERSION>().c_str(), kernels_.size(),
                 build_ms_, build_options_.c_str(), from_cache_, built, deferred.c_str());
  }
}

void ClContext::build_program(std::size_t i) {
  const ProgramFiles& pf = kPrograms[i];
  const char* file = pf.file;
  cl::Program::Sources sources{common_};
  std::string with = "kernels/common.cl";
  for (const char* h : pf.helpers) {
    sources.push_back(kernel_source(options_.kernel_dir, h));
    with += std::string(", kernels/") + h;
  }
  sources.push_back(kernel_source(options_.kernel_dir, file));
  const bool cache = !options_.binary_cache_dir.empty();
  const std::uint64_t key = cache ? program_key(sources, build_options_, device_) : 0;
  const std::string path = cache ? cache_path(options_.binary_cache_dir, file, key) : "";
  const std::vector<cl::Device> devices{device_.device};
  cl::Program program;
  bool built = false;
  if (cache) {
    const std::vector<unsigned char> bin = read_cached_binary(path, key);
    if (!bin.empty()) {
      try {  // any failure here means a stale or foreign binary: build from source instead
        cl::Program from_bin(context_, devices, cl::Program::Binaries{bin});
        from_bin.build(devices, build_options_.c_str());
        program = from_bin;
        built = true;
        ++from_cache_;
        std::error_code ec;  // in use: keep it among the newest (prune_cached_binaries); may fail read-only
        std::filesystem::last_write_time(path, std::filesystem::file_time_type::clock::now(), ec);
      } catch (const cl::Error&) {
      }
    }
  }
  if (!built) program = cl::Program(context_, sources);
  try {
    if (!built) program.build(devices, build_options_.c_str());
  } catch (const cl::BuildError& e) {
    std::string msg = std::string("clshade: building kernels/") + file + " (with " + with + ") failed; options: " +
                      build_options_;
    for (const auto& [dev, log] : e.getBuildLog())
      msg += "\n--- build log of " + dev.getInfo<CL_DEVICE_NAME>() + " ---\n" + log;
    throw ClError(msg);
  } catch (const cl::Error& e) {
    throw ClError(std::string("clshade: building kernels/") + file + " failed; options: " + build_options_ + ": " +
                  cl_error_message(e));
  }
  if (!built) {  // a successful build's log holds only warnings and remarks
    for (const auto& [dev, log] : program.getBuildInfo<CL_PROGRAM_BUILD_LOG>()) {
      std::istringstream lines(log);
      for (std::string line; std::getline(lines, line);)
        if (line.find("warning:") != std::string::npos)
          warnings_.push_back(std::string("kernels/") + file + ": " + line);
    }
  }
  if (cache && !built) {
    try {
      const std::vector<std::vector<unsigned char>> bins = program.getInfo<CL_PROGRAM_BINARIES>();
      if (bins.size() == 1 && !bins[0].empty()) {
        write_cached_binary(options_.binary_cache_dir, path, key, bins[0]);
        prune_cached_binaries(options_.binary_cache_dir, file, path);
      }
    } catch (const cl::Error&) {  // a device that cannot hand out binaries: no cache, nothing lost
    }
  }
  std::vector<cl::Kernel> ks;
  program.createKernels(&ks);
  std::vector<std::string> names;
  for (auto& k : ks) {
    names.push_back(k.getInfo<CL_KERNEL_FUNCTION_NAME>());
    kernels_[names.back()] = k;
  }
  // The deferrable list must be the program's kernels, or a deferred kernel would be unknown.
  if (!pf.deferrable.empty()) {
    std::vector<std::string> listed(pf.deferrable.begin(), pf.deferrable.end());
    std::sort(listed.begin(), listed.end());
    std::sort(names.begin(), names.end());
    if (listed != names)
      throw ClError(std::string("clshade: kernels/") + file +
                    "'s kernels differ from its deferrable list in render/cl/context.cpp (kPrograms)");
  }
  programs_[i] = program;
}

bool ClContext::has_kernel(const std::string& name) const { return kernels_.count(name) != 0; }

cl::Kernel& ClContext::kernel(const std::string& name) {
  auto it = kernels_.find(name);
  if (it == kernels_.end())  // a deferred program's kernel: build the program now
    for (std::size_t i = 0; i < std::size(kPrograms) && it == kernels_.end(); ++i)
      for (const char* k : kPrograms[i].deferrable)
        if (name == k && !programs_[i]()) {
          const auto t0 = std::chrono::steady_clock::now();
          build_program(i);
          const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
          build_ms_ += ms;
          if (options_.verbose)
            std::fprintf(stderr, "clshade: OpenCL program kernels/%s built on first use in %.0f ms\n", kPrograms[i].file, ms);
          it = kernels_.find(name);
          break;
        }
  if (it == kernels_.end()) throw ClError("clshade: kernel " + name + " is missing from kernels/*.cl");
  return it->second;
}

std::vector<std::string> list_opencl_devices() {
  std::vector<std::string> out;
  for (const auto& d : enumerate_cl_devices()) out.push_back(describe(d));
  return out;
}

bool opencl_available() {
  try {
    return !enumerate_cl_devices().empty();
  } catch (...) {
    return false;
  }
}

}  // namespace clshade
