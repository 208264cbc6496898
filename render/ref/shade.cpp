// Reference shading: the contract's Phong equation (docs/recipe.md section 9) for one sample
// (shade_sample, CPU twin of kernels/lighting.cl shade_sample) and for every pixel of a G-buffer
// (shade_gbuffer, CPU twin of kernels/shade.cl shade_gbuffer). Every light type; emission and
// ambient; no clamping.
#include <cmath>
#include <stdexcept>
#include <string>

#include "render/ref/reference.h"

namespace clshade::ref {
namespace {

struct V3 {
  float x, y, z;
};
V3 v3(const float a[3]) { return {a[0], a[1], a[2]}; }
V3 sub(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
V3 add(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
V3 scale(float s, V3 a) { return {s * a.x, s * a.y, s * a.z}; }
V3 neg(V3 a) { return {-a.x, -a.y, -a.z}; }
float dot(V3 a, V3 b) { return (a.x * b.x + a.y * b.y) + a.z * b.z; }
float length(V3 v) { return std::sqrt(dot(v, v)); }
// Shading directions (V, L, H): one division, then three multiplications by 1/len (recipe section 9).
V3 normalize(V3 v) {
  const float len = length(v);
  if (len == 0.0f) return {0.0f, 0.0f, 0.0f};
  return scale(1.0f / len, v);
}

// One light's weights, summed over its samples (one for point, spot and directional lights).
struct Weights {
  float wd = 0.0f;  // sum of f * (N.L)
  float ws = 0.0f;  // sum of f * S
};

// Adds one emitter's weights, scaled by f (f_rad*f_ang*f_emit); nothing when ndl <= 0 (the light is
// behind the surface). rv: R.V (phong, gouraud, flat); blinn_phong uses the unit L instead.
void add_weights(Weights& w, const FrameSetup& setup, const MaterialSetup& m, V3 n, V3 view, V3 l, float ndl,
                 float rv, float f) {
  if (!(ndl > 0.0f)) return;
  float base = rv;  // R.V (phong, gouraud, flat) or N.H (blinn_phong)
  if (setup.shading == ShadingMode::blinn_phong) {
    const V3 h = normalize(add(l, view));  // half vector H = (L+V)/|L+V|
    base = dot(n, h);
  }
  const float spec = std::pow(std::max(base, 0.0f), m.shininess);  // S = max(.,0)^n, x^0 = 1
  w.wd += f * ndl;
  w.ws += f * spec;
}

// A light's contribution from its weights: kd*I*wd + ks*I*ws per channel.
void add_light(glm::vec3& acc, const MaterialSetup& m, const float radiance[3], const Weights& w) {
  for (int c = 0; c < 3; ++c) acc[c] += (m.kd[c] * radiance[c]) * w.wd + (m.ks[c] * radiance[c]) * w.ws;
}

// A positional emitter at `pos` (point, spot, one area sample): Lv, 1/d, unit L, N.L, R.V and f_rad.
// Every cosine is the dot product with Lv times 1/d.
struct Incident {
  V3 lv;
  float inv_d;
  V3 l;
  float ndl;
  float rv;
  float f_rad;
};
Incident towards(V3 pos, V3 p, V3 n, V3 view, float ndv, const float att[3]) {
  const V3 lv = sub(pos, p);                    // Lv = light - P
  const float d = length(lv);                   // d = |Lv|
  if (d == 0.0f) return {lv, 0.0f, {0.0f, 0.0f, 0.0f}, 0.0f, 0.0f, 0.0f};  // at the light: L = 0, nothing
  const float inv_d = 1.0f / d;
  const float nlv = dot(n, lv);                 // N.Lv
  Incident in;
  in.lv = lv;
  in.inv_d = inv_d;
  in.l = scale(inv_d, lv);                      // L = Lv * (1/d)
  in.ndl = nlv * inv_d;                         // N.L = (N.Lv) * (1/d)
  in.rv = ((2.0f * nlv) * ndv - dot(lv, view)) * inv_d;  // R.V = (2(N.Lv)(N.V) - Lv.V) / d, R = 2(N.L)N - L
  in.f_rad = 1.0f / ((att[0] + att[1] * d) + att[2] * (d * d));  // 1/(a0 + a1 d + a2 d^2)
  return in;
}

}  // namespace

glm::vec3 shade_sample(const FrameSetup& setup, const MaterialSetup& m, glm::vec3 n_in, glm::vec3 p_in) {
  const V3 n{n_in.x, n_in.y, n_in.z};
  const V3 p{p_in.x, p_in.y, p_in.z};
  const V3 view = normalize(sub(v3(setup.eye), p));  // V = normalize(eye - P)
  const float ndv = dot(n, view);                     // N.V, once per sample
  glm::vec3 acc(0.0f);
  for (const LightSetup& light : setup.lights) {
    Weights w;
    switch (light.type) {
      case LightType::directional: {
        const V3 l = neg(v3(light.direction));      // L = -dir
        const float ndl = dot(n, l);                // N.L
        const float rv = (2.0f * ndl) * ndv - dot(l, view);  // R.V = 2(N.L)(N.V) - L.V
        add_weights(w, setup, m, n, view, l, ndl, rv, 1.0f);
        add_light(acc, m, light.radiance, w);
        break;
      }
      case LightType::point: {
        const Incident in = towards(v3(light.position), p, n, view, ndv, light.attenuation);
        add_weights(w, setup, m, n, view, in.l, in.ndl, in.rv, in.f_rad);
        add_light(acc, m, light.radiance, w);
        break;
      }
      case LightType::spot: {
        const Incident in = towards(v3(light.position), p, n, view, ndv, light.attenuation);
        const float ca = dot(v3(light.direction), neg(in.lv)) * in.inv_d;  // cos(alpha): axis vs light->P
        if (ca < light.cos_cutoff) break;                                   // outside the cone
        const float f_ang = light.exponent == 0.0f ? 1.0f : std::pow(ca, light.exponent);  // cos^n, x^0 = 1
        add_weights(w, setup, m, n, view, in.l, in.ndl, in.rv, in.f_rad * f_ang);
        add_light(acc, m, light.radiance, w);
        break;
      }
      case LightType::area: {
        const int k = light.samples;
        const float kk = static_cast<float>(k * k);
        const float sample_radiance[3] = {light.radiance[0] / kk, light.radiance[1] / kk, light.radiance[2] / kk};
        for (int a = 0; a < k; ++a) {
          const float fu = (static_cast<float>(a) + 0.5f) / static_cast<float>(k) - 0.5f;
          for (int b = 0; b < k; ++b) {
            const float fv = (static_cast<float>(b) + 0.5f) / static_cast<float>(k) - 0.5f;
            V3 s;  // sample position: (position + fu*u) + fv*v
            s.x = (light.position[0] + fu * light.u[0]) + fv * light.v[0];
            s.y = (light.position[1] + fu * light.u[1]) + fv * light.v[1];
            s.z = (light.position[2] + fu * light.u[2]) + fv * light.v[2];
            const Incident in = towards(s, p, n, view, ndv, light.attenuation);
            const float f_emit = std::max(0.0f, dot(v3(light.emit_normal), neg(in.lv)) * in.inv_d);  // emitter cosine
            add_weights(w, setup, m, n, view, in.l, in.ndl, in.rv, in.f_rad * f_emit);  // samples in order
          }
        }
        add_light(acc, m, sample_radiance, w);  // the samples' sums, once: radiance / (k*k)
        break;
      }
    }
  }
  glm::vec3 out;
  for (int c = 0; c < 3; ++c) out[c] = (m.emission[c] + m.ka[c] * setup.ambient[c]) + acc[c];  // I = e + ka Ia + sum
  return out;
}

MaterialSetup with_albedo(MaterialSetup m, const float albedo[3]) {
  for (int c = 0; c < 3; ++c) {
    if (m.kd[c] > 0.0f) {
      const float ka = m.ka[c] * (albedo[c] / m.kd[c]);  // ambient reflected like diffuse light
      if (std::isfinite(ka)) m.ka[c] = ka;                // (a quotient or product past float: as it was)
    }
    m.kd[c] = albedo[c];
  }
  return m;
}

Frame shade_gbuffer(const FrameSetup& setup, const GBuffer& g, const Outputs& outputs) {
  const std::size_t n = g.pixel_count();
  const bool gouraud = setup.shading == ShadingMode::gouraud;
  if (g.width != setup.width || g.height != setup.height)
    throw std::invalid_argument("shade_gbuffer: the G-buffer is not the frame's size");
  if (gouraud && g.colour.size() != 3 * n)
    throw std::invalid_argument("shade_gbuffer: gouraud shading needs the interpolated vertex colours");
  if (outputs.has(OutputChannel::z) && g.z.size() != n)
    throw std::invalid_argument("shade_gbuffer: a Z output needs a Z plane");
  if (outputs.has(OutputChannel::uv) && g.uv.size() != 2 * n)
    throw std::invalid_argument("shade_gbuffer: a UV output needs a UV plane");
  const bool albedo_plane = g.albedo.size() == 3 * n;
  Frame f;
  init_frame(f, setup, outputs);  // empty values: background, +inf, 0, kEmptyId
  for (std::size_t px = 0; px < n; ++px) {
    const std::uint32_t o = g.id[px];
    if (o == kEmptyId) continue;
    if (o >= setup.objects.size())
      throw std::invalid_argument("shade_gbuffer: object id " + std::to_string(o) + " has no object");
    // The pixel's material: its triangle's (a material plane), else the object's.
    const std::uint32_t mi = g.material.size() == n ? g.material[px] : setup.objects[o].material;
    if (mi >= setup.materials.size()) throw std::invalid_argument("shade_gbuffer: material index out of range");
    MaterialSetup m = setup.materials[mi];
    if (albedo_plane) {  // per-pixel kd, and ka with it
      const float a[3] = {g.albedo[px], g.albedo[n + px], g.albedo[2 * n + px]};
      m = with_albedo(m, a);
    }
    const glm::vec3 nrm(g.normal[px], g.normal[n + px], g.normal[2 * n + px]);
    const glm::vec3 pos(g.position[px], g.position[n + px], g.position[2 * n + px]);
    if (!f.rgba.empty()) {
      const glm::vec3 c = gouraud ? glm::vec3(g.colour[px], g.colour[n + px], g.colour[2 * n + px])
                                  : shade_sample(setup, m, nrm, pos);
      f.rgba[px] = c.x;
      f.rgba[n + px] = c.y;
      f.rgba[2 * n + px] = c.z;
      f.rgba[3 * n + px] = 1.0f;  // coverage
    }
    if (!f.z.empty()) f.z[px] = g.z[px];
    for (int c = 0; c < 3; ++c) {
      if (!f.normal.empty()) f.normal[std::size_t(c) * n + px] = nrm[c];
      if (!f.position.empty()) f.position[std::size_t(c) * n + px] = pos[c];
      if (!f.albedo.empty()) f.albedo[std::size_t(c) * n + px] = m.kd[c];
    }
    if (!f.id.empty()) f.id[px] = o;
    if (!f.uv.empty()) {
      f.uv[px] = g.uv[px];
      f.uv[n + px] = g.uv[n + px];
    }
  }
  return f;
}

}  // namespace clshade::ref
