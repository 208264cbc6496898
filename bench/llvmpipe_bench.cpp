// The comparison half of issue 3's speed bar: renders the scenes of render/scenarios/scenarios.h with Mesa's
// llvmpipe (headless OSMesa, GL core profile) and a per-pixel Phong shader equivalent to the contract's
// (render/ref/shade.cpp), and prints steady-state frame times (draw + readback). See bench/llvmpipe.md.
// --texture N adds each scene's textured twin (scenarios::textured_twin: the texture render_bench uses,
// uploaded once as GL_RGBA16 with its mips, trilinear); --samples lists MSAA sample counts (GL MSAA
// shades once per pixel and triangle, clshade once per sample: not the same work, docs say so).
#define GL_GLEXT_PROTOTYPES 1
#include <GL/gl.h>
#include <GL/glext.h>
#include <GL/osmesa.h>
#include <sys/resource.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "render/scenarios/scenarios.h"
#include "render/scene/frame_setup.h"
#include "render/image/exr.h"
#include "render/mesh/mesh.h"
#include "render/ref/reference.h"

namespace clshade::bench {
namespace {

using namespace scenarios;

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0, Clock::time_point t1) {
  return std::chrono::duration<double, std::milli>(t1 - t0).count();
}

// CPU time of the whole process (all llvmpipe threads), ms: shows how much of a frame was computing
// rather than waiting for a core on a loaded machine.
double process_cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

// --- Options ---------------------------------------------------------------------------------------

struct Options {
  std::vector<std::string> scenes;  // empty: all
  int frames = 0;                   // measured frames per scene; 0: the scene's default
  int warmup = -1;                  // warm-up frames; -1: the scene's default
  bool generic_shader = false;      // one shader with a run-time light loop instead of a specialised one
  bool check = false;               // also render frame 0 with clshade's reference and compare
  std::string batch_exr;            // instead of timing: render every camera once, write this EXR
  bool clshade_encoder = false;     // --batch-exr with clshade's encoder instead of OpenEXR's own writer
  std::string export_dir;           // write the scene as clshade JSON + OBJ meshes there, then exit
  int texture = 0;                  // also each scene's textured twin with an N x N texture
  std::vector<int> samples{1};      // MSAA sample counts to run each scene with (1: none)
};

void usage() {
  std::puts(
      "usage: llvmpipe_bench [--scene NAME]... [--frames N] [--warmup N] [--generic-shader] [--check]\n"
      "  Renders the issue-3 benchmark scenes (render/scenarios/scenarios.h) with Mesa llvmpipe through OSMesa\n"
      "  and prints median / p10 / p90 frame times (draw + glReadPixels of colour and Z).\n"
      "  --scene NAME       bunny, torus1m, torus4m, turntable, turntable5k (repeatable; default all)\n"
      "  --frames N         measured frames per scene (default 30 / 12 / 8; turntables 128)\n"
      "  --warmup N         warm-up frames before measuring (default 3; turntable 8)\n"
      "  --generic-shader   one shader looping over a uniform light count with a type switch, instead of\n"
      "                     the default shader specialised to the scene's light list\n"
      "  --check            render frame 0 with clshade's CPU reference too and print the differences\n"
      "  --batch-exr OUT    the whole-process figure (issue 9): no timing loop; render each camera of the\n"
      "                     (one) scene once and write every frame to OUT as a multi-part EXR (float RGBA + Z,\n"
      "                     ZIP) with OpenEXR's own writer on every core; prints the process's wall and CPU time\n"
      "  --clshade-encoder  --batch-exr through clshade's encoder (libdeflate on every core) instead\n"
      "  --export-scene DIR write the (one) scene as DIR/scene.json + DIR/obj<i>.obj for `clshade render` and exit\n"
      "  --texture N        also run each scene textured: planar uvs and an N x N trilinear RGBA16 texture (the\n"
      "                     twin render_bench --texture N renders)\n"
      "  --samples 1,4      MSAA sample counts per scene (multisampled FBO resolved by glBlitFramebuffer)\n"
      "  LP_NUM_THREADS (default 2 here) sets llvmpipe's rasterizer threads.");
}

int parse_int(const char* flag, const char* value) {
  char* end = nullptr;
  const long v = value ? std::strtol(value, &end, 10) : 0;
  if (!value || *end != '\0' || v < 0 || v > 100000)
    throw std::invalid_argument(std::string(flag) + ": expected an integer in [0, 100000]");
  return static_cast<int>(v);
}

Options parse_options(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const char* next = i + 1 < argc ? argv[i + 1] : nullptr;
    if (a == "--scene" && next) {
      o.scenes.push_back(next);
      ++i;
    } else if (a == "--frames") {
      o.frames = parse_int("--frames", next);
      ++i;
    } else if (a == "--warmup") {
      o.warmup = parse_int("--warmup", next);
      ++i;
    } else if (a == "--generic-shader") {
      o.generic_shader = true;
    } else if (a == "--check") {
      o.check = true;
    } else if (a == "--batch-exr" && next) {
      o.batch_exr = next;
      ++i;
    } else if (a == "--clshade-encoder") {
      o.clshade_encoder = true;
    } else if (a == "--export-scene" && next) {
      o.export_dir = next;
      ++i;
    } else if (a == "--texture") {
      o.texture = parse_int("--texture", next);
      ++i;
    } else if (a == "--samples" && next) {
      o.samples.clear();
      for (std::string rest = next; !rest.empty();) {
        const std::size_t comma = rest.find(',');
        o.samples.push_back(std::max(1, parse_int("--samples", rest.substr(0, comma).c_str())));
        rest = comma == std::string::npos ? "" : rest.substr(comma + 1);
      }
      ++i;
    } else if (a == "--help" || a == "-h") {
      usage();
      std::exit(0);
    } else {
      throw std::invalid_argument("unknown or incomplete option '" + a + "' (see --help)");
    }
  }
  return o;
}

// --- GL helpers ------------------------------------------------------------------------------------

void check_gl(const char* where) {
  const GLenum e = glGetError();
  if (e != GL_NO_ERROR) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "GL error 0x%04x after %s", e, where);
    throw std::runtime_error(buf);
  }
}

const char* gl_string(GLenum name) {
  const GLubyte* s = glGetString(name);
  return s ? reinterpret_cast<const char*>(s) : "(null)";
}

GLuint compile_shader(GLenum kind, const std::string& source, const char* what) {
  const GLuint sh = glCreateShader(kind);
  const char* src = source.c_str();
  glShaderSource(sh, 1, &src, nullptr);
  glCompileShader(sh);
  GLint ok = 0;
  glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[4096] = {0};
    glGetShaderInfoLog(sh, sizeof log, nullptr, log);
    throw std::runtime_error(std::string(what) + " shader failed to compile:\n" + log + "\n--- source ---\n" + source);
  }
  return sh;
}

// Owns the OSMesa context (llvmpipe); the default framebuffer is a 16x16 dummy, rendering goes to FBOs.
class GlContext {
 public:
  GlContext() {
    // Ask for 3.3 core (llvmpipe gives its highest core version); fall back to the compat profile.
    const int core[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0, OSMESA_STENCIL_BITS, 0,
                        OSMESA_ACCUM_BITS, 0, OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                        OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
    ctx_ = OSMesaCreateContextAttribs(core, nullptr);
    if (!ctx_) {
      const int compat[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0, OSMESA_PROFILE, OSMESA_COMPAT_PROFILE,
                            OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
      ctx_ = OSMesaCreateContextAttribs(compat, nullptr);
    }
    if (!ctx_) throw std::runtime_error("OSMesaCreateContextAttribs failed: no GL 3.3 context from OSMesa");
    if (!OSMesaMakeCurrent(ctx_, dummy_.data(), GL_UNSIGNED_BYTE, 16, 16))
      throw std::runtime_error("OSMesaMakeCurrent failed");
  }
  ~GlContext() { OSMesaDestroyContext(ctx_); }
  GlContext(const GlContext&) = delete;
  GlContext& operator=(const GlContext&) = delete;

 private:
  OSMesaContext ctx_ = nullptr;
  std::vector<unsigned char> dummy_ = std::vector<unsigned char>(4 * 16 * 16);
};

// --- Shaders ---------------------------------------------------------------------------------------

const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec2 a_uv;  // (0, 0) when the mesh has none (attribute disabled)
uniform mat4 u_clip_from_model;   // P * V * M (FrameSetup, rounded to float once)
uniform mat4 u_world_from_model;  // M
uniform mat4 u_eye_from_model;    // V * M
uniform mat3 u_normal_from_model; // inverse-transpose of M's 3x3
out vec3 v_world_position;
out vec3 v_world_normal;
out float v_eye_depth;
out vec2 v_uv;
void main() {
  vec4 p = vec4(a_position, 1.0);
  v_uv = a_uv;
  gl_Position = u_clip_from_model * p;
  v_world_position = (u_world_from_model * p).xyz;
  v_world_normal = u_normal_from_model * a_normal;
  v_eye_depth = -(u_eye_from_model * p).z;  // eye-space depth, positive (clshade's Z channel)
}
)";

// The contract's Phong equation, as render/ref/shade.cpp: I = e + ka*Ia + sum f_rad f_ang (kd Il N.L + ks Il S);
// nothing from a light with N.L <= 0; area lights as k*k point samples with the emitter cosine.
const char* kFragmentCommon = R"(
in vec3 v_world_position;
in vec3 v_world_normal;
in float v_eye_depth;
in vec2 v_uv;
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_depth;
struct LightGL {          // std140, 7 vec4 = 112 bytes; type: 0 point, 1 directional, 2 spot, 3 area
  vec4 position_type;     // xyz position, w type
  vec4 direction_exponent;// xyz unit direction (travel / cone axis), w spot exponent
  vec4 radiance_cutoff;   // xyz I_l = colour * intensity, w cos(cutoff)
  vec4 attenuation_k;     // xyz a0 a1 a2, w area samples k
  vec4 u;                 // area edge u
  vec4 v;                 // area edge v
  vec4 emit_normal;       // normalize(u x v)
};
layout(std140) uniform Lights { LightGL u_lights[LIGHT_ARRAY]; };
uniform int u_light_count;
uniform vec3 u_eye, u_ambient, u_ka, u_kd, u_ks, u_emission;
uniform float u_shininess;
uniform bool u_double_sided;
uniform sampler2D u_texture;
vec3 g_kd;  // u_kd, times the texture's RGB when TEXTURED

void add_contribution(inout vec3 acc, vec3 n, vec3 V, vec3 L, vec3 radiance, float f) {
  float ndl = dot(n, L);
  if (!(ndl > 0.0)) return;
#ifdef BLINN_PHONG
  float base = dot(n, normalize(L + V));        // N.H
#else
  float base = dot(2.0 * ndl * n - L, V);       // R.V, R = 2(N.L)N - L
#endif
  float s = u_shininess == 0.0 ? 1.0 : (base > 0.0 ? pow(base, u_shininess) : 0.0);  // max(.,0)^n, x^0 = 1
  acc += f * (g_kd * radiance * ndl + u_ks * radiance * s);
}
float towards(vec3 q, vec3 P, vec3 att, out vec3 L) {  // unit L to q, returns f_rad = 1/(a0 + a1 d + a2 d^2)
  vec3 lv = q - P;
  float d = length(lv);
  L = d > 0.0 ? lv / d : vec3(0.0);
  return 1.0 / ((att.x + att.y * d) + att.z * (d * d));
}
void directional_light(inout vec3 acc, vec3 n, vec3 V, vec3 P, LightGL l) {
  add_contribution(acc, n, V, -l.direction_exponent.xyz, l.radiance_cutoff.xyz, 1.0);
}
void point_light(inout vec3 acc, vec3 n, vec3 V, vec3 P, LightGL l) {
  vec3 L;
  float f_rad = towards(l.position_type.xyz, P, l.attenuation_k.xyz, L);
  add_contribution(acc, n, V, L, l.radiance_cutoff.xyz, f_rad);
}
void spot_light(inout vec3 acc, vec3 n, vec3 V, vec3 P, LightGL l) {
  vec3 L;
  float f_rad = towards(l.position_type.xyz, P, l.attenuation_k.xyz, L);
  float ca = dot(l.direction_exponent.xyz, -L);  // cos(alpha), axis vs light -> P
  if (ca < l.radiance_cutoff.w) return;          // outside the cone
  float e = l.direction_exponent.w;
  float f_ang = e == 0.0 ? 1.0 : pow(max(ca, 0.0), e);
  add_contribution(acc, n, V, L, l.radiance_cutoff.xyz, f_rad * f_ang);
}
void area_light(inout vec3 acc, vec3 n, vec3 V, vec3 P, LightGL l, int k) {
  float kf = float(k);
  vec3 radiance = l.radiance_cutoff.xyz / (kf * kf);
  for (int a = 0; a < k; ++a) {
    float fu = (float(a) + 0.5) / kf - 0.5;
    for (int b = 0; b < k; ++b) {
      float fv = (float(b) + 0.5) / kf - 0.5;
      vec3 L;
      float f_rad = towards(l.position_type.xyz + fu * l.u.xyz + fv * l.v.xyz, P, l.attenuation_k.xyz, L);
      float f_emit = max(0.0, dot(l.emit_normal.xyz, -L));
      add_contribution(acc, n, V, L, radiance, f_rad * f_emit);
    }
  }
}
)";

constexpr int kMaxLights = 256;  // the contract's default limit; 256 * 112 bytes fits a 64 KiB UBO

// Fragment shader: generic (run-time loop over u_light_count, type switch) or specialised to `lights`
// (one call per light with its type and area k known to the compiler; parameters still in the UBO).
std::string fragment_shader(const std::vector<LightSetup>& lights, ShadingMode shading, bool generic, bool textured) {
  std::string s = "#version 330 core\n";
  if (textured) s += "#define TEXTURED 1\n";
  if (shading == ShadingMode::blinn_phong) s += "#define BLINN_PHONG 1\n";
  const std::size_t array = generic ? kMaxLights : std::max<std::size_t>(lights.size(), 1);
  s += "#define LIGHT_ARRAY " + std::to_string(array) + "\n";
  s += kFragmentCommon;
  s += "void main() {\n"
       "  float len = length(v_world_normal);\n"
       "  vec3 n = len > 0.0 ? v_world_normal / len : vec3(0.0);\n"
       "  if (u_double_sided && !gl_FrontFacing) n = -n;\n"
       "  vec3 P = v_world_position;\n"
       "  vec3 V = normalize(u_eye - P);\n"
       "  vec3 acc = vec3(0.0);\n"
       "#ifdef TEXTURED\n"
       "  g_kd = u_kd * texture(u_texture, v_uv).rgb;\n"
       "#else\n"
       "  g_kd = u_kd;\n"
       "#endif\n";
  if (generic) {
    s += "  for (int i = 0; i < u_light_count; ++i) {\n"
         "    int t = int(u_lights[i].position_type.w);\n"
         "    if (t == 0) point_light(acc, n, V, P, u_lights[i]);\n"
         "    else if (t == 1) directional_light(acc, n, V, P, u_lights[i]);\n"
         "    else if (t == 2) spot_light(acc, n, V, P, u_lights[i]);\n"
         "    else area_light(acc, n, V, P, u_lights[i], int(u_lights[i].attenuation_k.w));\n"
         "  }\n";
  } else {
    for (std::size_t i = 0; i < lights.size(); ++i) {
      const std::string l = "u_lights[" + std::to_string(i) + "]";
      switch (lights[i].type) {
        case LightType::point: s += "  point_light(acc, n, V, P, " + l + ");\n"; break;
        case LightType::directional: s += "  directional_light(acc, n, V, P, " + l + ");\n"; break;
        case LightType::spot: s += "  spot_light(acc, n, V, P, " + l + ");\n"; break;
        case LightType::area:
          s += "  area_light(acc, n, V, P, " + l + ", " + std::to_string(lights[i].samples) + ");\n";
          break;
      }
    }
  }
  s += "  o_color = vec4((u_emission + u_ka * u_ambient) + acc, 1.0);\n"
       "  o_depth = v_eye_depth;\n"
       "}\n";
  return s;
}

// The UBO image of `lights` (std140 LightGL above).
std::vector<float> light_block(const std::vector<LightSetup>& lights) {
  std::vector<float> b;
  for (const LightSetup& l : lights) {
    const float type = l.type == LightType::point ? 0.0f
                       : l.type == LightType::directional ? 1.0f
                       : l.type == LightType::spot ? 2.0f : 3.0f;
    const float rows[7][4] = {
        {l.position[0], l.position[1], l.position[2], type},
        {l.direction[0], l.direction[1], l.direction[2], l.exponent},
        {l.radiance[0], l.radiance[1], l.radiance[2], l.cos_cutoff},
        {l.attenuation[0], l.attenuation[1], l.attenuation[2], static_cast<float>(l.samples)},
        {l.u[0], l.u[1], l.u[2], 0.0f},
        {l.v[0], l.v[1], l.v[2], 0.0f},
        {l.emit_normal[0], l.emit_normal[1], l.emit_normal[2], 0.0f}};
    for (const auto& r : rows) b.insert(b.end(), r, r + 4);
  }
  if (b.empty()) b.assign(28, 0.0f);  // a bound block may not be empty
  return b;
}

// --- One scene on the GPU side of GL ---------------------------------------------------------------

struct GpuMesh {
  GLuint vao = 0, vbo[4] = {0, 0, 0, 0};
  GLsizei index_count = 0;
};

GpuMesh upload_mesh(const Mesh& m) {
  GpuMesh g;
  glGenVertexArrays(1, &g.vao);
  glBindVertexArray(g.vao);
  glGenBuffers(4, g.vbo);
  glBindBuffer(GL_ARRAY_BUFFER, g.vbo[0]);
  glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(m.positions.size() * sizeof(float)), m.positions.data(),
               GL_STATIC_DRAW);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
  glEnableVertexAttribArray(0);
  glBindBuffer(GL_ARRAY_BUFFER, g.vbo[1]);
  glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(m.normals.size() * sizeof(float)), m.normals.data(),
               GL_STATIC_DRAW);
  glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
  glEnableVertexAttribArray(1);
  if (m.has_uvs()) {
    glBindBuffer(GL_ARRAY_BUFFER, g.vbo[3]);
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(m.uvs.size() * sizeof(float)), m.uvs.data(), GL_STATIC_DRAW);
    glVertexAttribPointer(2, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
    glEnableVertexAttribArray(2);
  }
  glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, g.vbo[2]);
  glBufferData(GL_ELEMENT_ARRAY_BUFFER, static_cast<GLsizeiptr>(m.indices.size() * sizeof(std::uint32_t)),
               m.indices.data(), GL_STATIC_DRAW);
  glBindVertexArray(0);
  g.index_count = static_cast<GLsizei>(m.indices.size());
  check_gl("mesh upload");
  return g;
}

struct Uniforms {
  GLint clip_from_model, world_from_model, eye_from_model, normal_from_model;
  GLint light_count, eye, ambient, ka, kd, ks, emission, shininess, double_sided;
};

struct Target {  // FBO: RGBA32F colour, R32F eye depth, 32F depth buffer
  GLuint fbo = 0, tex[2] = {0, 0}, depth = 0;
};

Target make_target(int w, int h) {
  Target t;
  glGenFramebuffers(1, &t.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, t.fbo);
  glGenTextures(2, t.tex);
  const GLenum internal[2] = {GL_RGBA32F, GL_R32F}, format[2] = {GL_RGBA, GL_RED};
  for (int i = 0; i < 2; ++i) {
    glBindTexture(GL_TEXTURE_2D, t.tex[i]);
    glTexImage2D(GL_TEXTURE_2D, 0, static_cast<GLint>(internal[i]), w, h, 0, format[i], GL_FLOAT, nullptr);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + static_cast<GLenum>(i), GL_TEXTURE_2D, t.tex[i], 0);
  }
  glGenRenderbuffers(1, &t.depth);
  glBindRenderbuffer(GL_RENDERBUFFER, t.depth);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT32F, w, h);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, t.depth);
  const GLenum bufs[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
  glDrawBuffers(2, bufs);
  const GLenum status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
  if (status != GL_FRAMEBUFFER_COMPLETE) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "FBO incomplete: 0x%04x", status);
    throw std::runtime_error(buf);
  }
  check_gl("FBO setup");
  return t;
}

// Every level of `t` as GL_RGBA16 (the same linear 16-bit texels clshade samples; rows top to bottom
// as GL's t = 0 row first, which is the recipe's v = 0), trilinear with the sampler's wraps.
GLuint upload_texture(const Texture& t) {
  GLuint id = 0;
  glGenTextures(1, &id);
  glBindTexture(GL_TEXTURE_2D, id);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 2);
  for (std::size_t l = 0; l < t.levels.size(); ++l) {
    const TextureLevel& lv = t.levels[l];
    glTexImage2D(GL_TEXTURE_2D, static_cast<GLint>(l), GL_RGBA16, lv.width, lv.height, 0, GL_RGBA, GL_UNSIGNED_SHORT,
                 t.texels.data() + 4 * lv.offset);
  }
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAX_LEVEL, static_cast<GLint>(t.levels.size() - 1));
  const bool mips = t.levels.size() > 1;
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, mips ? GL_LINEAR_MIPMAP_LINEAR : GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  auto wrap = [](WrapMode w) {
    return w == WrapMode::clamp ? GL_CLAMP_TO_EDGE : w == WrapMode::mirrored_repeat ? GL_MIRRORED_REPEAT : GL_REPEAT;
  };
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, wrap(t.sampler.wrap_s));
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, wrap(t.sampler.wrap_t));
  check_gl("texture upload");
  return id;
}

// The multisampled twin of make_target (renderbuffers of `samples` samples), resolved into it.
Target make_msaa_target(int w, int h, int samples) {
  GLint max_samples = 0;
  glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
  if (samples > max_samples)
    throw std::runtime_error("MSAA " + std::to_string(samples) + "x: GL_MAX_SAMPLES is " + std::to_string(max_samples));
  Target t;
  glGenFramebuffers(1, &t.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, t.fbo);
  GLuint rb[3] = {0, 0, 0};
  glGenRenderbuffers(3, rb);
  const GLenum internal[3] = {GL_RGBA32F, GL_R32F, GL_DEPTH_COMPONENT32F};
  const GLenum attach[3] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_DEPTH_ATTACHMENT};
  for (int i = 0; i < 3; ++i) {
    glBindRenderbuffer(GL_RENDERBUFFER, rb[i]);
    glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, internal[i], w, h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, attach[i], GL_RENDERBUFFER, rb[i]);
  }
  t.tex[0] = rb[0];  // renderbuffers here (free_msaa_target)
  t.tex[1] = rb[1];
  t.depth = rb[2];
  const GLenum bufs[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
  glDrawBuffers(2, bufs);
  if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
    throw std::runtime_error("multisampled FBO incomplete");
  check_gl("MSAA FBO setup");
  return t;
}

void free_msaa_target(Target& t) {
  glDeleteFramebuffers(1, &t.fbo);
  const GLuint rb[3] = {t.tex[0], t.tex[1], t.depth};
  glDeleteRenderbuffers(3, rb);
}

void free_target(Target& t) {
  glDeleteFramebuffers(1, &t.fbo);
  glDeleteTextures(2, t.tex);
  glDeleteRenderbuffers(1, &t.depth);
}

// --- Statistics ------------------------------------------------------------------------------------

struct Summary {
  double p10 = 0, median = 0, p90 = 0;
};

Summary summarize(std::vector<double> v) {
  Summary s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) {  // linear interpolation between closest ranks
    const double x = q * static_cast<double>(v.size() - 1);
    const std::size_t i = static_cast<std::size_t>(x);
    const double f = x - static_cast<double>(i);
    return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
  };
  s.p10 = at(0.1);
  s.median = at(0.5);
  s.p90 = at(0.9);
  return s;
}

struct Coverage {
  std::size_t covered = 0, lit = 0, finite_depth = 0;
};

// Coverage = alpha > 0 (the shader writes 1, the clear 0); lit = covered with some RGB > 0.
Coverage count_coverage(const std::vector<float>& rgba, const std::vector<float>& depth) {
  Coverage c;
  const std::size_t n = depth.size();
  for (std::size_t i = 0; i < n; ++i) {
    const float* p = &rgba[4 * i];
    if (p[3] > 0.0f) {
      ++c.covered;
      if (p[0] > 0.0f || p[1] > 0.0f || p[2] > 0.0f) ++c.lit;
    }
    if (std::isfinite(depth[i])) ++c.finite_depth;
  }
  return c;
}

// --- The benchmark of one scene --------------------------------------------------------------------

struct SceneResult {
  std::string name;
  std::size_t triangles = 0;
  int width = 0, height = 0, lights = 0, evaluations = 0, frames = 0, cameras = 1;
  Summary frame, draw, readback, cpu;
  double batch_ms = 0;  // turntable: median wall time of one pass over all cameras
  Coverage coverage;
};

class SceneBench {
 public:
  // `texture` > 0: the scene's textured twin; `samples` > 1: MSAA with that many samples.
  SceneBench(const BenchScene& spec, const Options& opt, int texture = 0, int samples = 1)
      : spec_(spec), opt_(opt), samples_(samples) {
    scene_ = build_bench_scene(spec);
    if (texture > 0) scene_ = textured_twin(scene_, texture);
    scene_.outputs.samples = samples;  // what --check's reference renders (its own sample pattern)
    name_ = spec.name + (samples > 1 ? "@s" + std::to_string(samples) : "") +
            (texture > 0 ? "+tex" + std::to_string(texture) : "");
    for (const auto& [n, m] : scene_.materials)
      if (m.kd_texture && !texture_) texture_ = upload_texture(*m.kd_texture->image.texture);
    for (std::size_t c = 0; c < scene_.cameras.size(); ++c) setups_.push_back(prepare_frame(scene_, c));
    const FrameSetup& s0 = setups_.front();
    if (s0.shading != ShadingMode::phong && s0.shading != ShadingMode::blinn_phong)
      throw std::invalid_argument(spec.name + ": llvmpipe_bench implements phong and blinn_phong only");
    if (s0.lights.size() > static_cast<std::size_t>(kMaxLights))
      throw std::invalid_argument(spec.name + ": more than 256 lights");
    for (const Object& o : scene_.objects) meshes_.push_back(upload_mesh(*o.mesh.mesh));
    build_program(s0);
    target_ = make_target(s0.width, s0.height);
    if (samples_ > 1) msaa_ = make_msaa_target(s0.width, s0.height, samples_);
    const std::size_t px = static_cast<std::size_t>(s0.width) * static_cast<std::size_t>(s0.height);
    rgba_.assign(4 * px, 0.0f);  // host buffers allocated and touched once (page faults are slow here)
    depth_.assign(px, 0.0f);
  }
  ~SceneBench() {
    for (GpuMesh& g : meshes_) {
      glDeleteVertexArrays(1, &g.vao);
      glDeleteBuffers(4, g.vbo);
    }
    glDeleteBuffers(1, &ubo_);
    glDeleteProgram(program_);
    free_target(target_);
    if (samples_ > 1) free_msaa_target(msaa_);
    if (texture_) glDeleteTextures(1, &texture_);
  }
  SceneBench(const SceneBench&) = delete;
  SceneBench& operator=(const SceneBench&) = delete;

  SceneResult run() {
    const bool turntable = setups_.size() > 1;
    const int warmup = opt_.warmup >= 0 ? opt_.warmup : (turntable ? 8 : 3);
    int frames = opt_.frames;
    if (frames == 0) frames = spec_.name == "bunny" ? 30 : spec_.name == "torus1m" ? 12 : spec_.name == "torus4m" ? 8 : 128;
    frames = std::max(frames, 1);
    for (int i = 0; i < warmup; ++i) render(setups_[static_cast<std::size_t>(i) % setups_.size()]);
    std::vector<double> total, draw, readback, cpu, batches;
    double batch = 0;
    for (int i = 0; i < frames; ++i) {
      const std::size_t cam = static_cast<std::size_t>(i) % setups_.size();
      const double c0 = process_cpu_ms();
      const auto [d, r] = render(setups_[cam]);
      cpu.push_back(process_cpu_ms() - c0);
      draw.push_back(d);
      readback.push_back(r);
      total.push_back(d + r);
      batch += d + r;
      if (cam + 1 == setups_.size()) {
        batches.push_back(batch);
        batch = 0;
      }
    }
    SceneResult res;
    res.name = name_;
    res.triangles = spec_.triangle_count();
    res.width = spec_.width;
    res.height = spec_.height;
    res.lights = static_cast<int>(spec_.lights.size());
    res.evaluations = spec_.light_evaluations();
    res.frames = frames;
    res.cameras = static_cast<int>(setups_.size());
    res.frame = summarize(total);
    res.draw = summarize(draw);
    res.readback = summarize(readback);
    res.cpu = summarize(cpu);
    res.batch_ms = turntable ? summarize(batches).median : 0;
    // The image of camera 0, rendered last, is the one checked (and compared with the reference).
    render(setups_.front());
    res.coverage = count_coverage(rgba_, depth_);
    return res;
  }

  // Every camera once, each read back into a Frame as clshade lays it out (planar, row 0 at the top;
  // eye Z with +inf where empty): what a program built on llvmpipe hands to an EXR writer.
  std::vector<Frame> render_batch() {
    std::vector<Frame> frames;
    for (const FrameSetup& s : setups_) {
      render(s);
      Frame f;
      f.width = s.width;
      f.height = s.height;
      const std::size_t w = std::size_t(s.width), h = std::size_t(s.height), n = w * h;
      f.rgba.resize(4 * n);
      f.z.resize(n);
      for (std::size_t y = 0; y < h; ++y)
        for (std::size_t x = 0; x < w; ++x) {
          const std::size_t r = y * w + x, g = (h - 1 - y) * w + x;
          for (std::size_t c = 0; c < 4; ++c) f.rgba[c * n + r] = rgba_[4 * g + c];
          f.z[r] = depth_[g];
        }
      frames.push_back(std::move(f));
    }
    return frames;
  }

  // Compares the last rendered image (camera 0) with clshade's CPU reference; prints the differences.
  void compare_with_reference() const {
    const FrameSetup& s = setups_.front();
    const Frame ref = ref::render_frame(s, scene_.outputs);
    const std::size_t w = static_cast<std::size_t>(s.width), h = static_cast<std::size_t>(s.height), n = w * h;
    std::size_t only_gl = 0, only_ref = 0, both = 0, colour_off = 0;
    double max_abs = 0, sum_abs = 0, max_z_rel = 0;
    for (std::size_t y = 0; y < h; ++y)
      for (std::size_t x = 0; x < w; ++x) {
        const std::size_t r = y * w + x;            // reference: row 0 at the top, planar
        const std::size_t g = (h - 1 - y) * w + x;  // GL: row 0 at the bottom, interleaved
        const bool in_ref = ref.rgba[3 * n + r] > 0.0f, in_gl = rgba_[4 * g + 3] > 0.0f;
        if (in_ref != in_gl) {
          ++(in_gl ? only_gl : only_ref);
          continue;
        }
        if (!in_ref) continue;
        ++both;
        double worst = 0;
        for (std::size_t c = 0; c < 3; ++c)
          worst = std::max(worst, std::fabs(double{ref.rgba[c * n + r]} - double{rgba_[4 * g + c]}));
        max_abs = std::max(max_abs, worst);
        sum_abs += worst;
        if (worst > 1e-3) ++colour_off;
        const double zr = ref.z[r], zg = depth_[g];
        max_z_rel = std::max(max_z_rel, std::fabs(zr - zg) / std::max(zr, 1e-30));
      }
    std::printf("  check %-11s vs reference: covered by both %zu, only GL %zu, only ref %zu (%.4f%% of pixels); "
                "colour max|d| %.3g mean %.3g, %zu px > 1e-3; Z max rel %.3g\n",
                name_.c_str(), both, only_gl, only_ref, 100.0 * static_cast<double>(only_gl + only_ref) / static_cast<double>(n),
                max_abs, both ? sum_abs / static_cast<double>(both) : 0.0, colour_off, max_z_rel);
  }

 private:
  void build_program(const FrameSetup& s) {
    const GLuint vs = compile_shader(GL_VERTEX_SHADER, kVertexShader, "vertex");
    const GLuint fs = compile_shader(
        GL_FRAGMENT_SHADER, fragment_shader(s.lights, s.shading, opt_.generic_shader, texture_ != 0), "fragment");
    program_ = glCreateProgram();
    glAttachShader(program_, vs);
    glAttachShader(program_, fs);
    glLinkProgram(program_);
    GLint ok = 0;
    glGetProgramiv(program_, GL_LINK_STATUS, &ok);
    if (!ok) {
      char log[4096] = {0};
      glGetProgramInfoLog(program_, sizeof log, nullptr, log);
      throw std::runtime_error(std::string("shader program failed to link: ") + log);
    }
    glDeleteShader(vs);
    glDeleteShader(fs);
    auto loc = [&](const char* name) { return glGetUniformLocation(program_, name); };
    u_ = {loc("u_clip_from_model"), loc("u_world_from_model"), loc("u_eye_from_model"), loc("u_normal_from_model"),
          loc("u_light_count"), loc("u_eye"), loc("u_ambient"), loc("u_ka"), loc("u_kd"), loc("u_ks"),
          loc("u_emission"), loc("u_shininess"), loc("u_double_sided")};
    const std::vector<float> block = light_block(s.lights);
    GLint max_block = 0;
    glGetIntegerv(GL_MAX_UNIFORM_BLOCK_SIZE, &max_block);
    const std::size_t want = (opt_.generic_shader ? kMaxLights : std::max<std::size_t>(s.lights.size(), 1)) * 112;
    if (want > static_cast<std::size_t>(max_block))
      throw std::runtime_error("light block of " + std::to_string(want) + " bytes exceeds GL_MAX_UNIFORM_BLOCK_SIZE");
    glGenBuffers(1, &ubo_);
    glBindBuffer(GL_UNIFORM_BUFFER, ubo_);
    std::vector<float> padded = block;
    padded.resize(want / sizeof(float), 0.0f);
    glBufferData(GL_UNIFORM_BUFFER, static_cast<GLsizeiptr>(padded.size() * sizeof(float)), padded.data(),
                 GL_STATIC_DRAW);
    const GLuint index = glGetUniformBlockIndex(program_, "Lights");
    if (index == GL_INVALID_INDEX) throw std::runtime_error("uniform block Lights not found");
    glUniformBlockBinding(program_, index, 0);
    glBindBufferBase(GL_UNIFORM_BUFFER, 0, ubo_);
    glUseProgram(program_);
    glUniform1i(u_.light_count, static_cast<GLint>(s.lights.size()));
    glUniform3fv(u_.ambient, 1, s.ambient);
    glUniform1i(loc("u_texture"), 0);  // texture unit 0 (-1 location without TEXTURED: ignored)
    check_gl("program setup");
  }

  // One frame: clear, draw every object, glFinish (draw); then glReadPixels of colour and Z (readback).
  std::pair<double, double> render(const FrameSetup& s) {
    const auto t0 = Clock::now();
    glBindFramebuffer(GL_FRAMEBUFFER, samples_ > 1 ? msaa_.fbo : target_.fbo);
    if (texture_) {
      glActiveTexture(GL_TEXTURE0);
      glBindTexture(GL_TEXTURE_2D, texture_);
    }
    glViewport(0, 0, s.width, s.height);
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);  // nearer wins; on a tie the earlier (lower) triangle stays
    const float inf = std::numeric_limits<float>::infinity(), one = 1.0f;
    glClearBufferfv(GL_COLOR, 0, s.background);
    glClearBufferfv(GL_COLOR, 1, &inf);
    glClearBufferfv(GL_DEPTH, 0, &one);
    glUseProgram(program_);
    glUniform3fv(u_.eye, 1, s.eye);
    for (std::size_t i = 0; i < s.objects.size(); ++i) {
      const ObjectSetup& o = s.objects[i];
      const MaterialSetup& m = s.materials[o.material];
      glUniformMatrix4fv(u_.clip_from_model, 1, GL_FALSE, o.clip_from_model);
      glUniformMatrix4fv(u_.world_from_model, 1, GL_FALSE, o.world_from_model);
      glUniformMatrix4fv(u_.eye_from_model, 1, GL_FALSE, o.eye_from_model);
      glUniformMatrix3fv(u_.normal_from_model, 1, GL_FALSE, o.normal_from_model);
      glUniform3fv(u_.ka, 1, m.ka);
      glUniform3fv(u_.kd, 1, m.kd);
      glUniform3fv(u_.ks, 1, m.ks);
      glUniform3fv(u_.emission, 1, m.emission);
      glUniform1f(u_.shininess, m.shininess);
      glUniform1i(u_.double_sided, m.double_sided ? 1 : 0);
      if (m.double_sided) {
        glDisable(GL_CULL_FACE);
      } else {
        glEnable(GL_CULL_FACE);  // CCW front faces, as the contract
        glCullFace(GL_BACK);
      }
      glBindVertexArray(meshes_[i].vao);
      glDrawElements(GL_TRIANGLES, meshes_[i].index_count, GL_UNSIGNED_INT, nullptr);
    }
    if (samples_ > 1) {  // resolve both colour attachments (colour averaged, eye Z averaged too)
      glBindFramebuffer(GL_READ_FRAMEBUFFER, msaa_.fbo);
      glBindFramebuffer(GL_DRAW_FRAMEBUFFER, target_.fbo);
      for (GLenum a : {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1}) {
        glReadBuffer(a);
        glDrawBuffers(1, &a);
        glBlitFramebuffer(0, 0, s.width, s.height, 0, 0, s.width, s.height, GL_COLOR_BUFFER_BIT, GL_NEAREST);
      }
      const GLenum bufs[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
      glDrawBuffers(2, bufs);
      glBindFramebuffer(GL_FRAMEBUFFER, target_.fbo);
    }
    glFinish();
    const auto t1 = Clock::now();
    glPixelStorei(GL_PACK_ALIGNMENT, 4);
    glReadBuffer(GL_COLOR_ATTACHMENT0);
    glReadPixels(0, 0, s.width, s.height, GL_RGBA, GL_FLOAT, rgba_.data());
    glReadBuffer(GL_COLOR_ATTACHMENT1);
    glReadPixels(0, 0, s.width, s.height, GL_RED, GL_FLOAT, depth_.data());
    const auto t2 = Clock::now();
    check_gl("frame");
    return {ms_since(t0, t1), ms_since(t1, t2)};
  }

  BenchScene spec_;
  Options opt_;
  int samples_ = 1;
  std::string name_;     // the scene's name, @sN with MSAA, +texN textured
  GLuint texture_ = 0;   // the textured twin's one texture
  Target msaa_;
  Scene scene_;
  std::vector<FrameSetup> setups_;
  std::vector<GpuMesh> meshes_;
  GLuint program_ = 0, ubo_ = 0;
  Uniforms u_{};
  Target target_;
  std::vector<float> rgba_, depth_;
};

// --export-scene: the scene as `clshade render` reads it (bench_scene_json), meshes as OBJ.
int export_scene(const BenchScene& spec, const std::string& dir) {
  auto write = [](const std::string& path, const std::string& text) {
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (!f || std::fwrite(text.data(), 1, text.size(), f) != text.size() || std::fclose(f) != 0)
      throw std::runtime_error("cannot write " + path);
  };
  write(dir + "/scene.json", bench_scene_json(spec));
  std::string meshes;
  for (std::size_t i = 0; i < spec.objects.size(); ++i) {
    const std::string path = dir + "/obj" + std::to_string(i) + ".obj";
    write(path, write_obj(make_bench_mesh(spec.objects[i])));
    meshes += " --mesh obj" + std::to_string(i) + "=" + path;
  }
  std::printf("wrote %s/scene.json; render it with: clshade render %s/scene.json%s -o OUT.exr\n", dir.c_str(),
              dir.c_str(), meshes.c_str());
  return 0;
}

// --batch-exr: the whole process from main() to the file written, for one scene.
int batch_exr(const BenchScene& spec, const Options& opt, Clock::time_point started) {
  GlContext context;
  SceneBench bench(spec, opt);
  const auto t_setup = Clock::now();
  const std::vector<Frame> frames = bench.render_batch();
  const auto t_render = Clock::now();
  ExrEncodeOptions eo;
  eo.openexr_zip = !opt.clshade_encoder;
  Outputs outputs;
  outputs.channels = {OutputChannel::rgba, OutputChannel::z};
  outputs.pixel_type = PixelType::float32;
  outputs.compression = "zip";
  set_exr_threads(0);  // every core, for OpenEXR's pool as for clshade's chunks
  write_exr_bytes(opt.batch_exr, encode_exr(frames, outputs, frames.size() > 1, eo));
  const auto t_done = Clock::now();
  std::printf("llvmpipe_bench --batch-exr %s: %zu frames %dx%d, %s encoder (%d threads): setup (context, meshes, "
              "compile) %.0f ms, render+readback %.0f ms, encode+write %.0f ms; whole process %.0f ms wall, %.0f ms "
              "CPU\n",
              spec.name.c_str(), frames.size(), spec.width, spec.height,
              opt.clshade_encoder ? "clshade (libdeflate)" : "OpenEXR's own", exr_threads(),
              ms_since(started, t_setup), ms_since(t_setup, t_render), ms_since(t_render, t_done),
              ms_since(started, t_done), process_cpu_ms());
  return 0;
}

int run(int argc, char** argv) {
  const auto started = Clock::now();
  const Options opt = parse_options(argc, argv);
  std::vector<BenchScene> scenes;
  if (opt.scenes.empty()) {
    scenes = bench_scenes();
  } else {
    for (const std::string& n : opt.scenes) scenes.push_back(find_bench_scene(n));
  }
  if (!opt.export_dir.empty() || !opt.batch_exr.empty()) {
    if (scenes.size() != 1) throw std::invalid_argument("--export-scene and --batch-exr take one --scene");
    if (!opt.export_dir.empty()) return export_scene(scenes[0], opt.export_dir);
    setenv("LP_NUM_THREADS", "2", 0);
    setenv("GALLIUM_DRIVER", "llvmpipe", 0);
    return batch_exr(scenes[0], opt, started);
  }

  // llvmpipe reads these when the context's screen is created; keep what the caller set.
  setenv("LP_NUM_THREADS", "2", 0);
  setenv("GALLIUM_DRIVER", "llvmpipe", 0);
  GlContext context;
  const std::string renderer = gl_string(GL_RENDERER);
  std::printf("llvmpipe_bench: GL_RENDERER \"%s\", GL_VERSION \"%s\"\n", renderer.c_str(), gl_string(GL_VERSION));
  std::printf("  LP_NUM_THREADS=%s GALLIUM_DRIVER=%s; %s shader; target RGBA32F colour + R32F eye Z + 32F depth;\n"
              "  frame = clear + draw + glFinish (draw) + glReadPixels RGBA/FLOAT and RED/FLOAT (readback)\n",
              std::getenv("LP_NUM_THREADS"), std::getenv("GALLIUM_DRIVER"),
              opt.generic_shader ? "generic (run-time light loop)" : "specialised (light list compiled in)");
  if (renderer.find("llvmpipe") == std::string::npos)
    std::fprintf(stderr, "llvmpipe_bench: warning: the renderer is not llvmpipe, figures are not comparable\n");
  std::fflush(stdout);

  std::vector<SceneResult> results;
  bool ok = true;
  std::vector<int> textures{0};  // each scene untextured, then its textured twin with --texture
  if (opt.texture > 0) textures.push_back(opt.texture);
  for (const BenchScene& spec : scenes)
    for (int samples : opt.samples)
      for (int texture : textures) {
    GLint max_samples = 0;
    glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
    if (samples > 1 && samples > max_samples) {
      std::printf("  %-11s MSAA %dx skipped: GL_MAX_SAMPLES is %d\n", spec.name.c_str(), samples, max_samples);
      continue;
    }
    const auto t0 = Clock::now();
    SceneBench bench(spec, opt, texture, samples);
    const double setup_ms = ms_since(t0, Clock::now());
    SceneResult r = bench.run();
    std::printf("  %-11s %s: setup (mesh generation + upload + compile) %.0f ms, %d frames measured\n",
                r.name.c_str(), spec.description.c_str(), setup_ms, r.frames);
    if (opt.check) bench.compare_with_reference();
    std::fflush(stdout);
    // With MSAA the resolve averages eye Z too: a partly covered edge pixel mixes in the clear's +inf
    // (clshade keeps Z single-sample at the pixel centre), so there only most covered pixels are finite.
    const bool z_ok = samples > 1 ? r.coverage.finite_depth <= r.coverage.covered &&
                                        r.coverage.finite_depth * 100 >= r.coverage.covered * 99
                                  : r.coverage.finite_depth == r.coverage.covered;
    if (r.coverage.covered == 0 || r.coverage.lit == 0 || !z_ok) {
      std::fprintf(stderr, "llvmpipe_bench: %s: bad image (covered %zu, lit %zu, finite Z %zu): not timing a render\n",
                   r.name.c_str(), r.coverage.covered, r.coverage.lit, r.coverage.finite_depth);
      ok = false;
    }
    results.push_back(r);
  }

  std::printf("\n%-17s %8s %9s %6s %5s | %-24s | %8s %8s | %8s | %s\n", "scene", "tris", "size", "lights", "evals",
              "frame ms p10/median/p90", "draw", "readback", "cpu ms", "coverage");
  for (const SceneResult& r : results) {
    char size[32], frame[48];
    std::snprintf(size, sizeof size, "%dx%d", r.width, r.height);
    std::snprintf(frame, sizeof frame, "%.1f / %.1f / %.1f", r.frame.p10, r.frame.median, r.frame.p90);
    const double px = static_cast<double>(r.width) * static_cast<double>(r.height);
    std::printf("%-17s %8zu %9s %6d %5d | %-24s | %8.1f %8.1f | %8.1f | %.1f%%\n", r.name.c_str(), r.triangles, size,
                r.lights, r.evaluations, frame, r.draw.median, r.readback.median, r.cpu.median,
                100.0 * static_cast<double>(r.coverage.covered) / px);
    if (r.cameras > 1)
      std::printf("%-11s (per frame of a %d-camera batch; one whole pass over the cameras: median %.0f ms)\n", "",
                  r.cameras, r.batch_ms);
  }
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  std::printf("medians; draw and readback split the frame; cpu ms = process CPU time per frame (all threads)\n"
              "peak RSS %.0f MiB (whole run)\n", static_cast<double>(ru.ru_maxrss) / 1024.0);
  double load[3] = {0, 0, 0};
  if (getloadavg(load, 3) == 3 && load[0] > 1.5)
    std::printf("warning: load average %.1f on this machine: other processes took CPU, figures are high\n", load[0]);
  return ok ? 0 : 1;
}

}  // namespace
}  // namespace clshade::bench

int main(int argc, char** argv) {
  try {
    return clshade::bench::run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "llvmpipe_bench: %s\n", e.what());
    return 2;
  }
}
