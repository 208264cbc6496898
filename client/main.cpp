// clshade: the command-line front end. Local commands (render, preview, gen, devices) run in-process;
// with --server URL (or CLSHADE_SERVER) the same commands go to a clshade-server (client/remote.cpp).
// Exit codes: 0 success, 2 bad request or usage (message names the path/line), 1 anything else.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <future>
#include <iterator>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/args.h"
#include "render/error.h"
#include "render/backend.h"
#include "render/batch_exr.h"
#include "render/cpu_time.h"
#include "render/image/frame_pool.h"
#include "render/image/exr.h"
#include "render/image/image_decode.h"
#include "render/limits.h"
#include "render/mesh/mesh.h"
#include "render/image/preview.h"
#include "render/renderer.h"
#include "render/scene/gltf_scene.h"
#include "render/scene/scene_json.h"
#if CLSHADE_HAVE_CL
#include "render/cl/cl_renderer.h"
#include "render/image/compare.h"
#endif
#if CLSHADE_HAVE_REMOTE
#include "client/remote.h"
#endif

namespace clshade {
namespace {

constexpr int kExitOk = 0, kExitFailure = 1, kExitBadRequest = 2;

// A usage error: printed with a hint to --help, exit code 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

const char* kMainHelp = R"(clshade: render triangle meshes to OpenEXR with OpenCL (or the CPU reference)

usage: clshade [--server URL] COMMAND [options]

commands:
  render SCENE.json -o OUT.exr   render a scene (docs/scene.md) to an EXR
  preview IN.exr -o OUT.png      tone-mapped PNG of an EXR (colour, depth, normals, ids, contact sheet)
  gen SHAPE -o MESH.(ply|obj)    write a generated mesh: sphere, torus, plane, box, blob
  devices                        list the OpenCL devices
  upload, submit, jobs, fetch, cancel, delete, info   (remote mode only, see --server)

global options:
  --server URL    send the command to a clshade-server (env CLSHADE_SERVER); the key may be
                  the password of the URL (http://clshade:KEY@host:port)
  --api-key-file FILE
                  the server's API key, read from FILE (env CLSHADE_API_KEY holds the key itself;
                  --api-key KEY works too but shows the key to other users of this machine in ps)
  --cacert FILE   for an https:// server: the CA certificate(s), PEM, its certificate must chain to
                  (env CLSHADE_CA_CERT; default: the system's store); always verified
  -h, --help      this text; `clshade COMMAND --help` explains a command

exit codes: 0 success, 2 bad request (the message names the JSON path or file line), 1 other errors
)";

const char* kRenderHelp = R"(usage: clshade render SCENE.json|SCENE.gltf|SCENE.glb -o OUT.exr [options]

Renders every camera of SCENE.json (single-part EXR for "camera", multi-part for "cameras").
SCENE.json may be "-" for standard input. A glTF 2.0 file (.gltf, its buffers and images embedded or
files next to it, or .glb) is a scene too (docs/scene.md, "glTF scenes"): every camera it places is a frame (a batch
when there are several), lit by its KHR_lights_punctual lights or, without any, by a light rig.

options:
  -o, --output OUT.exr      where to write the EXR (required); a batch's ZIP/ZIPS parts go into it
                            as each frame is encoded, and a render that fails removes it
  --mesh NAME=PATH          resolves an object's "mesh": "part:NAME" to a mesh file (.obj, .ply,
                            .stl, .gltf, .glb; an OBJ's mtllib and map_Kd files are read next to it,
                            never outside its folder); repeatable
  --texture NAME=PATH       resolves a material's "kd_texture": "part:NAME" to a PNG or JPEG file;
                            repeatable
  --backend B               opencl, reference or auto (default auto: OpenCL when a device exists,
                            else the reference, with a warning)
  --cl-device D             OpenCL device: a name substring or PLATFORM:DEVICE indices
                            (env CLSHADE_CL_DEVICE); a choice that matches nothing is an error
  --cl-binary-cache DIR|off  OpenCL program binaries of earlier runs, so that the next start loads
                            them instead of building from source (env CLSHADE_CL_BINARY_CACHE;
                            default $XDG_CACHE_HOME/clshade/cl-binaries, else
                            ~/.cache/clshade/cl-binaries); off builds every program from source
  --verify                  also render with the reference and compare per channel; exit 1 past
                            the tolerance (prints differing pixels, max abs and rel differences)
  --exr-threads N           EXR encoder threads (default 0: all cores)
  --no-pipeline             render every frame, then encode them (the order before the pipeline,
                            for comparisons; by default frame i is encoded while frame i+1 renders)
  -q, --quiet               print nothing on success

glTF scenes only:
  --size WxH                image size (default 640x480)
  --camera N                render only the file's camera N (in node order, from 0)
  --lights RIG.json         light rig for a file without lights (docs/drake.md; default: a
                            light at the camera, along its view, intensity 1)
  --channels LIST           output channels, e.g. rgba,z,id (default rgba,z)
  --pixel-type half|float   (default half)
)";

const char* kPreviewHelp = R"(usage: clshade preview IN.exr -o OUT.png [options]

Writes what a person wants to look at: colour scaled by 2^EV, clamped and sRGB-encoded.

options:
  -o, --output OUT.png   where to write the PNG (required)
  --exposure EV          exposure in stops (default 0)
  --view V               color (default), depth, normal or id
  --part N               which part of a multi-part (batch) EXR (default 0)
  --sheet COLS           lay every part out as a contact sheet with COLS columns
)";

const char* kGenHelp = R"(usage: clshade gen SHAPE -o MESH [options]

Writes a generated mesh (binary PLY, or OBJ when MESH ends in .obj). Shapes and their defaults:
  sphere   --radius 1 --segments 64 --rings 32
  torus    --radius 1 --minor 0.35 --segments 96 --rings 48
  plane    --size 10 --segments 1             (y = 0, normal +y)
  box      --size 1
  blob     --radius 1 --segments 64 --rings 40   (a lumpy ~5k-triangle sphere)
)";

struct Args {
  std::vector<std::string> items;
  std::size_t pos = 0;
  bool done() const { return pos >= items.size(); }
  const std::string& next() { return items[pos++]; }
  std::string value(const std::string& flag) {
    if (done()) throw UsageError(flag + " needs a value");
    return next();
  }
};

double parse_number(const std::string& flag, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(v)) throw UsageError(flag + ": not a number: " + text);
  return v;
}

int parse_int(const std::string& flag, const std::string& text, int lo, int hi) {
  const std::optional<int> v = parse_int_arg(text, lo, hi);
  if (!v) throw UsageError(flag + ": must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return *v;
}

std::string read_text(const std::string& path, std::uint64_t max_bytes) {
  std::ostringstream ss;
  if (path == "-") {
    ss << std::cin.rdbuf();
  } else {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw UsageError("cannot read " + path);
    ss << in.rdbuf();
  }
  std::string text = ss.str();
  if (text.size() > max_bytes) throw RequestError("", "scene is larger than " + std::to_string(max_bytes) + " bytes");
  return text;
}

// " (upload 0.1 ms, raster 4.2 ms, ...)": the backend's phases in kPhaseOrder, then any others.
std::string phase_list(const PhaseTimes& times) {
  if (times.empty() || (times.size() == 1 && times.count("render"))) return "";  // the reference: nothing to split
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(1);
  bool first = true;
  auto emit = [&](const std::string& name, double ms) {
    os << (first ? " (" : ", ") << name << " " << ms << " ms";
    first = false;
  };
  for (const char* name : kPhaseOrder)
    if (const auto it = times.find(name); it != times.end()) emit(it->first, it->second);
  for (const auto& [name, ms] : times)
    if (std::find_if(std::begin(kPhaseOrder), std::end(kPhaseOrder), [&](const char* o) { return name == o; }) ==
        std::end(kPhaseOrder))
      emit(name, ms);
  os << ")";
  return os.str();
}

std::string channel_list(const Outputs& o) {
  static const char* names[] = {"rgba (R,G,B,A)", "z (Z)", "n (N.X,N.Y,N.Z)", "p (P.X,P.Y,P.Z)",
                                "albedo (albedo.R,G,B)", "id (id)", "uv (UV.U,UV.V)"};
  static_assert(std::size(names) == static_cast<std::size_t>(OutputChannel::uv) + 1, "one name per OutputChannel");
  std::string s;
  for (OutputChannel c : o.channels) s += (s.empty() ? "" : ", ") + std::string(names[static_cast<int>(c)]);
  return s;
}

// `binary_cache`: --cl-binary-cache's value ("off" = "") when given; else the environment's, else the
// per-user folder.
std::unique_ptr<Renderer> make_backend(const std::string& backend, const std::string& cl_device,
                                       const std::optional<std::string>& binary_cache, bool quiet) {
  BackendChoice c;
  c.backend = backend;
  c.cl_device = cl_device;
  c.binary_cache = binary_cache;
  c.binary_cache_default = user_binary_cache_dir();
  c.defer_programs = true;  // one render: a program it does not launch is never built
  c.verbose = !quiet;
  c.warn = [](const std::string& m) { std::cerr << "clshade: warning: " << m << "\n"; };
  try {
    return make_renderer(c);
  } catch (const std::invalid_argument&) {
    throw UsageError("--backend: must be opencl, reference or auto");
  }
}

bool ends_with(const std::string& s, const std::string& suffix) {
  if (s.size() < suffix.size()) return false;
  for (std::size_t i = 0; i < suffix.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(s[s.size() - suffix.size() + i])) != suffix[i]) return false;
  return true;
}

// Options of a glTF scene (render --size/--camera/--lights/--channels/--pixel-type).
struct GltfCliOptions {
  GltfSceneOptions scene;
  std::string rig_path;
  std::string channels, pixel_type;
  bool given = false;  // any of them was given (an error for a JSON scene)
};

Scene load_gltf_cli(const std::string& path, const GltfCliOptions& o, const Limits& limits, bool quiet) {
  const std::string bytes = read_text(path, limits.max_mesh_bytes);
  const bool binary = bytes.size() >= 4 && bytes.compare(0, 4, "glTF") == 0;
  // Image files the glTF names: next to it only (folder_resources), as for an OBJ's MTL and map_Kd.
  const std::uint64_t max_file = std::max(limits.max_mesh_bytes, limits.max_texture_decoded_bytes + (1u << 20));
  GltfScene g = load_gltf_scene(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(bytes.data()),
                                                              bytes.size()),
                                binary, o.scene, limits, folder_resources(path, max_file));
  Scene& s = g.scene;
  if (!g.file_has_lights) {
    const LightRig rig =
        o.rig_path.empty() ? headlight_rig() : parse_light_rig(read_text(o.rig_path, limits.max_json_bytes), limits);
    s.ambient = rig.ambient;
    s.background = rig.background;
    // The rig's camera lights follow the first camera (they are fixed to it in a single frame).
    s.lights = rig_lights(rig, s.cameras.at(0).view);
  }
  if (!o.channels.empty() || !o.pixel_type.empty()) {
    // The contract's own reader checks the names (docs/scene.md, Outputs).
    nlohmann::json outputs = nlohmann::json::object();
    if (!o.channels.empty()) {
      outputs["channels"] = nlohmann::json::array();
      std::stringstream ss(o.channels);
      for (std::string item; std::getline(ss, item, ',');) outputs["channels"].push_back(item);
    }
    if (!o.pixel_type.empty()) outputs["pixel_type"] = o.pixel_type;
    s.outputs = parse_outputs(outputs.dump(), limits);
  }
  if (!quiet)
    for (const std::string& w : g.warnings) std::cerr << "clshade: " << path << ": " << w << "\n";
  return std::move(g.scene);
}

int cmd_render(Args& a) {
  std::string scene_path, out_path, backend = "auto", cl_device;
  std::map<std::string, std::string> parts;
  std::map<std::string, std::string> texture_parts;  // --texture NAME=PATH
  bool verify = false, quiet = false, pipelined = true;
  int exr_threads = 0;
  std::optional<std::string> binary_cache;  // --cl-binary-cache
  GltfCliOptions gltf;
  if (const char* env = std::getenv("CLSHADE_CL_DEVICE")) cl_device = env;
  while (!a.done()) {
    const std::string arg = a.next();
    if (arg == "-h" || arg == "--help") {
      std::cout << kRenderHelp;
      return kExitOk;
    } else if (arg == "-o" || arg == "--output") {
      out_path = a.value(arg);
    } else if (arg == "--mesh") {
      const std::string v = a.value(arg);
      const auto eq = v.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == v.size()) throw UsageError("--mesh: expected NAME=PATH");
      parts[v.substr(0, eq)] = v.substr(eq + 1);
    } else if (arg == "--texture") {
      const std::string v = a.value(arg);
      const auto eq = v.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == v.size()) throw UsageError("--texture: expected NAME=PATH");
      texture_parts[v.substr(0, eq)] = v.substr(eq + 1);
    } else if (arg == "--backend") {
      backend = a.value(arg);
    } else if (arg == "--cl-device") {
      cl_device = a.value(arg);
    } else if (arg == "--cl-binary-cache") {
      const std::string v = a.value(arg);
      binary_cache = v == "off" ? std::string() : v;
    } else if (arg == "--verify") {
      verify = true;
    } else if (arg == "--exr-threads") {
      exr_threads = parse_int(arg, a.value(arg), 0, 256);
    } else if (arg == "--no-pipeline") {
      pipelined = false;
    } else if (arg == "-q" || arg == "--quiet") {
      quiet = true;
    } else if (arg == "--size") {
      const std::string v = a.value(arg);
      const auto x = v.find('x');
      if (x == std::string::npos) throw UsageError("--size: expected WIDTHxHEIGHT");
      gltf.scene.width = parse_int(arg, v.substr(0, x), 1, kImageSideBound);
      gltf.scene.height = parse_int(arg, v.substr(x + 1), 1, kImageSideBound);
      gltf.given = true;
    } else if (arg == "--camera") {
      gltf.scene.camera = parse_int(arg, a.value(arg), 0, 1 << 20);
      gltf.given = true;
    } else if (arg == "--lights") {
      gltf.rig_path = a.value(arg);
      gltf.given = true;
    } else if (arg == "--channels") {
      gltf.channels = a.value(arg);
      gltf.given = true;
    } else if (arg == "--pixel-type") {
      gltf.pixel_type = a.value(arg);
      gltf.given = true;
    } else if (!arg.empty() && arg[0] == '-' && arg != "-") {
      throw UsageError("render: unknown option " + arg);
    } else if (scene_path.empty()) {
      scene_path = arg;
    } else {
      throw UsageError("render: unexpected argument " + arg);
    }
  }
  if (scene_path.empty()) throw UsageError("render: SCENE.json is required");
  if (out_path.empty()) throw UsageError("render: -o OUT.exr is required");

  const Limits limits;
  const auto t0 = std::chrono::steady_clock::now();
  const bool is_gltf = ends_with(scene_path, ".gltf") || ends_with(scene_path, ".glb");
  if (gltf.given && !is_gltf) throw UsageError("render: --size, --camera, --lights, --channels and --pixel-type are for .gltf/.glb scenes");
  // The backend starts (device, program builds, warm-up) on its own thread while this one parses the
  // scene and loads its meshes: neither needs the other, and there are two cores or more.
  std::chrono::steady_clock::time_point t_started;
  std::future<std::unique_ptr<Renderer>> starting = std::async(std::launch::async, [&] {
    std::unique_ptr<Renderer> r = make_backend(backend, cl_device, binary_cache, quiet);
    t_started = std::chrono::steady_clock::now();
    return r;
  });
  Scene scene = is_gltf ? load_gltf_cli(scene_path, gltf, limits, quiet)
                        : parse_scene(read_text(scene_path, limits.max_json_bytes), limits);
  std::map<std::string, std::shared_ptr<const Mesh>> loaded;
  resolve_meshes(scene, [&](const MeshRef& ref) -> std::shared_ptr<const Mesh> {
    if (ref.kind != MeshRef::Kind::part) return nullptr;  // sha256 ids live on a server
    auto it = parts.find(ref.key);
    if (it == parts.end()) return nullptr;
    auto& slot = loaded[ref.key];
    if (!slot) {
      slot = std::make_shared<const Mesh>(load_mesh_file(it->second, limits));
      if (!quiet)
        for (const std::string& w : slot->warnings) std::cerr << "clshade: " << it->second << ": " << w << "\n";
    }
    return slot;
  }, limits);
  // "kd_texture": "part:NAME" from --texture NAME=PATH (a path the user gave; the files an OBJ's MTL
  // names are read by load_mesh_file, next to the OBJ only).
  resolve_textures(scene, [&](const TextureRef& ref) -> std::shared_ptr<const DecodedImage> {
    if (ref.kind != TextureRef::Kind::part) return nullptr;  // sha256 ids live on a server
    auto it = texture_parts.find(ref.key);
    if (it == texture_parts.end()) return nullptr;
    std::ifstream in(it->second, std::ios::binary);
    if (!in) throw UsageError("--texture " + ref.key + ": cannot read " + it->second);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    try {
      return std::make_shared<const DecodedImage>(decode_image(
          std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()), limits));
    } catch (const ImageError& e) {
      throw RequestError("", "--texture " + ref.key + "=" + it->second + ": " + e.what());
    }
  }, limits);

  const auto t_parsed = std::chrono::steady_clock::now();
  // While the backend starts (~100 ms of PoCL and program builds after the parse, on the other
  // thread), this one faults in the pages of the frames the batch renders into: as many as the
  // pipeline holds at once (render/batch_exr.h). In this VM a fresh page costs ~3.6 ms per MiB, and
  // the renderer's first frames paid it on the batch's critical path (frame_alloc ~14 ms of 32
  // 512x512 float frames), with the other core idle.
  std::vector<Frame> spare;
  if (!verify)
    for (std::size_t i = 0; i < std::min(scene.cameras.size(), kMaxFramesInFlight + 1); ++i)
      spare.push_back(FramePool::prefaulted(scene.outputs, std::size_t(scene.width) * std::size_t(scene.height)));
  const auto t_spare = std::chrono::steady_clock::now();
  // Kept until the process exits, never destroyed: its programs' LLVM modules take PoCL 10-20 ms to
  // free, for nothing at exit (held by a static, so a leak checker sees it as reachable).
  static Renderer* kept_until_exit;
  kept_until_exit = starting.get().release();
  Renderer& renderer = *kept_until_exit;
  if (!spare.empty() && renderer.backend_name() == "opencl") {  // its frames' planes, as made above
    const std::size_t keep = spare.size() * FramePool::capacity_bytes(spare[0]);
    renderer.recycle(std::move(spare), keep);
  }
  PhaseTimes times;
  set_exr_threads(exr_threads);  // 0 (the default): every core, as --help says
  const auto t1 = std::chrono::steady_clock::now();
  const double cpu1 = process_cpu_ms();  // the batch's CPU time from here: are both cores busy?
  auto ms = [](auto d) { return std::chrono::duration<double, std::milli>(d).count(); };
  // "backend start S ms (beside parse+load; W ms after it)": its own time, then what was left to wait.
  const std::string start_text = "backend start " + std::to_string(int(ms(t_started - t0) + 0.5)) +
                                 " ms (beside parse+load; " + std::to_string(int(ms(t1 - t_parsed) + 0.5)) +
                                 " ms after it, of which " + std::to_string(int(ms(t_spare - t_parsed) + 0.5)) +
                                 " ms making the batch's frames)";
  const char* colour = scene.outputs.pixel_type == PixelType::half ? "half" : "float";
  const std::size_t frame_count = scene.cameras.size();
  auto headline = [&] {
    std::cout << "wrote " << out_path << ": " << frame_count << (scene.batch ? " part(s)" : " frame") << ", "
              << scene.width << "x" << scene.height << ", channels " << channel_list(scene.outputs) << ", " << colour
              << " colour, " << scene.outputs.compression << " compression\n";
  };

  if (!verify) {  // the pipeline: frame i encodes while frame i + 1 renders (render/batch_exr.h)
    BatchExrOptions bo;
    bo.pipelined = pipelined;
    bo.path = out_path;  // written straight from the compressed chunks
    const BatchExrResult r = render_batch_exr(renderer, scene, bo, &times);
    const auto t3 = std::chrono::steady_clock::now();
    const double batch_cpu = process_cpu_ms() - cpu1;
    if (!quiet) {
      headline();
      // Only phases that ran, each measured where it ran; the backend's own phases inside "render".
      std::cout << "backend " << renderer.backend_name() << " on " << renderer.device_name() << "; parse+load "
                << ms(t_parsed - t0) << " ms, " << start_text << ", render " << r.render_ms
                << " ms" << phase_list(times) << ", encode " << r.encode_ms << " ms ("
                << clshade::exr_threads() << " threads, "
                << (pipelined ? "overlapping the render; " + std::to_string(int(r.tail_ms + 0.5)) + " ms after it"
                              : std::string("after the render"))
                << "; writing the file " << r.assemble_ms << " ms at the end"
                << (r.parts_written_early > 0
                        ? ", " + std::to_string(int(r.early_write_ms + 0.5)) + " ms as frames were encoded (" +
                              std::to_string(r.parts_written_early) + " of " + std::to_string(r.frames) + " parts)"
                        : std::string())
                << "), batch (render to written file) " << ms(t3 - t1) << " ms wall, " << batch_cpu
                << " ms CPU = " << batch_cpu / std::max(ms(t3 - t1), 1e-3) << "x, total " << ms(t3 - t0) << " ms\n";
    }
    return kExitOk;
  }

  std::vector<Frame> frames = renderer.render(scene, &times);
  const auto t2 = std::chrono::steady_clock::now();

  int status = kExitOk;
#if CLSHADE_HAVE_CL
  if (renderer.backend_name() == "reference") {
    std::cerr << "clshade: --verify: the primary backend is already the reference; nothing to compare\n";
    status = kExitFailure;
  } else {
    std::vector<Frame> ref_frames = make_reference_renderer()->render(scene, nullptr);
    // The textured tier (docs/opencl.md, tolerances): a trilinear LOD comes from log2, which OpenCL C
    // does not round correctly, so textured albedo may differ in the last float bits.
    CompareTolerances tol = default_tolerances();
    if (scene_samples_textures(scene)) tol.albedo = {1e-6, 1e-6};
    for (std::size_t i = 0; i < frames.size(); ++i) {
      const FrameDiff diff = compare_frames(frames[i], ref_frames[i], tol);
      std::cout << "verify frame " << i << ":\n" << diff.report();
      if (!diff.ok()) status = kExitFailure;
    }
    std::cout << (status == kExitOk ? "verify: PASS\n" : "verify: FAIL (outside tolerance)\n");
  }
#else
  std::cerr << "clshade: --verify needs the OpenCL backend, which this build lacks\n";
  status = kExitFailure;
#endif

  const auto t_verified = std::chrono::steady_clock::now();
  const std::vector<std::uint8_t> exr = encode_exr(frames, scene.outputs, scene.batch);
  const auto t_encoded = std::chrono::steady_clock::now();
  write_exr_bytes(out_path, exr);
  const auto t3 = std::chrono::steady_clock::now();
  if (!quiet) {
    headline();
    std::cout << "backend " << renderer.backend_name() << " on " << renderer.device_name() << "; parse+load "
              << ms(t_parsed - t0) << " ms, " << start_text << ", render " << ms(t2 - t1)
              << " ms" << phase_list(times) << ", verify " << ms(t_verified - t2) << " ms, encode "
              << ms(t_encoded - t_verified) << " ms (" << clshade::exr_threads() << " threads), write "
              << ms(t3 - t_encoded) << " ms\n";
  }
  return status;
}

int cmd_preview(Args& a) {
  std::string in_path, out_path;
  PreviewOptions o;
  while (!a.done()) {
    const std::string arg = a.next();
    if (arg == "-h" || arg == "--help") {
      std::cout << kPreviewHelp;
      return kExitOk;
    } else if (arg == "-o" || arg == "--output") {
      out_path = a.value(arg);
    } else if (arg == "--exposure") {
      o.exposure = parse_number(arg, a.value(arg));
    } else if (arg == "--part") {
      o.part = parse_int(arg, a.value(arg), 0, 1 << 20);
    } else if (arg == "--sheet") {
      o.sheet_columns = parse_int(arg, a.value(arg), 1, 1024);
    } else if (arg == "--view") {
      const std::string v = a.value(arg);
      if (v == "color" || v == "colour") o.view = PreviewView::color;
      else if (v == "depth") o.view = PreviewView::depth;
      else if (v == "normal") o.view = PreviewView::normal;
      else if (v == "id") o.view = PreviewView::id;
      else throw UsageError("--view: must be color, depth, normal or id");
    } else if (!arg.empty() && arg[0] == '-') {
      throw UsageError("preview: unknown option " + arg);
    } else if (in_path.empty()) {
      in_path = arg;
    } else {
      throw UsageError("preview: unexpected argument " + arg);
    }
  }
  if (in_path.empty() || out_path.empty()) throw UsageError("preview: IN.exr and -o OUT.png are required");
  const std::vector<Frame> frames = read_exr_file(in_path, ExrReadPolicy{});
  if (o.sheet_columns == 0 && o.part >= static_cast<int>(frames.size()))
    throw UsageError("--part: the file has " + std::to_string(frames.size()) + " part(s)");
  const Rgba8Image img = make_preview(frames, o);
  const std::vector<std::uint8_t> png = encode_preview_png(img);
  std::ofstream out(out_path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(png.data()), static_cast<std::streamsize>(png.size()));
  if (!out) throw std::runtime_error("cannot write " + out_path);
  std::cout << "wrote " << out_path << " (" << img.width << "x" << img.height << ")\n";
  return kExitOk;
}

int cmd_gen(Args& a) {
  if (a.done()) throw UsageError("gen: SHAPE is required");
  const std::string shape = a.next();
  if (shape == "-h" || shape == "--help") {
    std::cout << kGenHelp;
    return kExitOk;
  }
  std::string out_path;
  std::map<std::string, double> p;
  while (!a.done()) {
    const std::string arg = a.next();
    if (arg == "-o" || arg == "--output") out_path = a.value(arg);
    else if (arg == "--radius" || arg == "--minor" || arg == "--size") p[arg] = parse_number(arg, a.value(arg));
    else if (arg == "--segments" || arg == "--rings") p[arg] = parse_int(arg, a.value(arg), 1, 8192);
    else throw UsageError("gen: unknown option " + arg);
  }
  if (out_path.empty()) throw UsageError("gen: -o MESH is required");
  auto get = [&](const char* key, double def) { return p.count(key) ? p[key] : def; };
  auto f = [](double v) { return static_cast<float>(v); };
  auto i = [](double v) { return static_cast<int>(v); };
  Mesh mesh;
  if (shape == "sphere") mesh = make_uv_sphere(f(get("--radius", 1)), i(get("--segments", 64)), i(get("--rings", 32)));
  else if (shape == "torus")
    mesh = make_torus(f(get("--radius", 1)), f(get("--minor", 0.35)), i(get("--segments", 96)), i(get("--rings", 48)));
  else if (shape == "plane")
    mesh = make_plane(f(get("--size", 10)), f(get("--size", 10)), i(get("--segments", 1)), i(get("--segments", 1)));
  else if (shape == "box") mesh = make_box(f(get("--size", 1)), f(get("--size", 1)), f(get("--size", 1)));
  else if (shape == "blob") mesh = make_blob(f(get("--radius", 1)), i(get("--segments", 64)), i(get("--rings", 40)));
  else throw UsageError("gen: unknown shape " + shape + " (sphere, torus, plane, box, blob)");
  std::ofstream out(out_path, std::ios::binary);
  if (out_path.size() > 4 && out_path.substr(out_path.size() - 4) == ".obj") {
    out << write_obj(mesh);
  } else {
    const std::vector<std::uint8_t> bytes = write_ply(mesh);
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  }
  if (!out) throw std::runtime_error("cannot write " + out_path);
  std::cout << "wrote " << out_path << ": " << mesh.vertex_count() << " vertices, " << mesh.triangle_count()
            << " triangles\n";
  return kExitOk;
}

int cmd_devices() {
#if CLSHADE_HAVE_CL
  const auto devices = list_opencl_devices();
  if (devices.empty()) std::cout << "no OpenCL devices\n";
  for (const auto& d : devices) std::cout << d << "\n";
  return kExitOk;
#else
  std::cout << "this build has no OpenCL backend\n";
  return kExitFailure;
#endif
}

int run(int argc, char** argv) {
  Args a;
  for (int k = 1; k < argc; ++k) a.items.emplace_back(argv[k]);
  std::string server;
  if (const char* env = std::getenv("CLSHADE_SERVER")) server = env;
  std::string api_key;
  if (const char* env = std::getenv("CLSHADE_API_KEY")) api_key = env;
  std::string ca_cert;
  if (const char* env = std::getenv("CLSHADE_CA_CERT")) ca_cert = env;
  // Global options come before the command.
  while (!a.done() && !a.items[a.pos].empty() && a.items[a.pos][0] == '-') {
    const std::string arg = a.next();
    if (arg == "-h" || arg == "--help") {
      std::cout << kMainHelp;
      return kExitOk;
    } else if (arg == "--server") {
      server = a.value(arg);
    } else if (arg == "--api-key") {
      api_key = a.value(arg);
    } else if (arg == "--cacert") {
      ca_cert = a.value(arg);
    } else if (arg == "--api-key-file") {
      const std::string path = a.value(arg);
      std::ifstream in(path, std::ios::binary);
      if (!in) throw UsageError("--api-key-file " + path + ": cannot open");
      std::getline(in, api_key);
      while (!api_key.empty() && (api_key.back() == '\r' || api_key.back() == ' ')) api_key.pop_back();
      if (api_key.empty()) throw UsageError("--api-key-file " + path + ": the first line is empty");
    } else {
      throw UsageError("unknown option " + arg);
    }
  }
  if (a.done()) {
    std::cerr << kMainHelp;
    return kExitBadRequest;
  }
  const std::string cmd = a.next();
  if (!server.empty() && cmd != "preview" && cmd != "gen" && cmd != "devices") {
#if CLSHADE_HAVE_REMOTE
    std::vector<std::string> rest(a.items.begin() + static_cast<std::ptrdiff_t>(a.pos - 1), a.items.end());
    return remote_main(server, api_key, ca_cert, rest);
#else
    throw UsageError("this build has no remote mode");
#endif
  }
  if (cmd == "render") return cmd_render(a);
  if (cmd == "preview") return cmd_preview(a);
  if (cmd == "gen") return cmd_gen(a);
  if (cmd == "devices") return cmd_devices();
  if (cmd == "upload" || cmd == "submit" || cmd == "jobs" || cmd == "fetch" || cmd == "cancel" || cmd == "delete" ||
      cmd == "info")
    throw UsageError(cmd + " talks to a server: give --server URL or set CLSHADE_SERVER");
  throw UsageError("unknown command " + cmd + " (see clshade --help)");
}

}  // namespace
}  // namespace clshade

int main(int argc, char** argv) {
  using namespace clshade;
  try {
    return run(argc, argv);
  } catch (const UsageError& e) {
    std::cerr << "clshade: " << e.what() << " (see clshade --help)\n";
    return kExitBadRequest;
  } catch (const RequestError& e) {
    std::cerr << "clshade: bad request: " << e.what() << "\n";
    return kExitBadRequest;
  } catch (const MeshError& e) {
    std::cerr << "clshade: bad mesh: " << e.what() << "\n";
    return kExitBadRequest;
  } catch (const CostError& e) {
    std::cerr << "clshade: over a limit: " << e.what() << "\n";
    return kExitBadRequest;
  } catch (const std::exception& e) {
    std::cerr << "clshade: error: " << e.what() << "\n";
    return kExitFailure;
  }
}
