// Reference shading: the contract's Phong equation (docs/recipe.md section 9) for one sample.
// CPU twin of the shading kernel. Every light type; emission and ambient; no clamping.
#include <cmath>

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
V3 normalize(V3 v) {
  const float len = length(v);
  if (len == 0.0f) return {0.0f, 0.0f, 0.0f};
  return {v.x / len, v.y / len, v.z / len};
}

// One light's diffuse + specular contribution for unit L from the sample, scaled by f (f_rad*f_ang*f_emit).
// Adds nothing when N.L <= 0 (the light is behind the surface).
void add_contribution(glm::vec3& acc, const FrameSetup& setup, const MaterialSetup& m, V3 n, V3 view, V3 l,
                      const float radiance[3], float f) {
  const float ndl = dot(n, l);
  if (!(ndl > 0.0f)) return;
  float base;  // R.V (phong, gouraud, flat) or N.H (blinn_phong)
  if (setup.shading == ShadingMode::blinn_phong) {
    const V3 h = normalize(add(l, view));  // half vector H = (L+V)/|L+V|
    base = dot(n, h);
  } else {
    const V3 r = sub(scale(2.0f * ndl, n), l);  // R = 2(N.L)N - L
    base = dot(r, view);
  }
  const float spec = std::pow(std::max(base, 0.0f), m.shininess);  // S = max(.,0)^n, x^0 = 1
  for (int c = 0; c < 3; ++c) {
    const float diffuse = m.kd[c] * radiance[c] * ndl;
    const float specular = m.ks[c] * radiance[c] * spec;
    acc[c] += f * (diffuse + specular);
  }
}

// A positional emitter at `pos` (point, spot, one area sample): unit L, distance d and f_rad.
struct Incident {
  V3 l;
  float d;
  float f_rad;
};
Incident towards(V3 pos, V3 p, const float att[3]) {
  const V3 lv = sub(pos, p);                    // Lv = light - P
  const float d = length(lv);                   // d = |Lv|
  const V3 l = normalize(lv);                   // L = Lv / d
  const float f_rad = 1.0f / ((att[0] + att[1] * d) + att[2] * (d * d));  // 1/(a0 + a1 d + a2 d^2)
  return {l, d, f_rad};
}

}  // namespace

glm::vec3 shade_sample(const FrameSetup& setup, const MaterialSetup& m, glm::vec3 n_in, glm::vec3 p_in) {
  const V3 n{n_in.x, n_in.y, n_in.z};
  const V3 p{p_in.x, p_in.y, p_in.z};
  const V3 view = normalize(sub(v3(setup.eye), p));  // V = normalize(eye - P)
  glm::vec3 acc(0.0f);
  for (const LightSetup& light : setup.lights) {
    switch (light.type) {
      case LightType::directional: {
        add_contribution(acc, setup, m, n, view, neg(v3(light.direction)), light.radiance, 1.0f);  // L = -dir
        break;
      }
      case LightType::point: {
        const Incident in = towards(v3(light.position), p, light.attenuation);
        add_contribution(acc, setup, m, n, view, in.l, light.radiance, in.f_rad);
        break;
      }
      case LightType::spot: {
        const Incident in = towards(v3(light.position), p, light.attenuation);
        const float ca = dot(v3(light.direction), neg(in.l));  // cos(alpha): axis vs light->P
        if (ca < light.cos_cutoff) break;                      // outside the cone
        const float f_ang = light.exponent == 0.0f ? 1.0f : std::pow(ca, light.exponent);  // cos^n, x^0 = 1
        add_contribution(acc, setup, m, n, view, in.l, light.radiance, in.f_rad * f_ang);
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
            const Incident in = towards(s, p, light.attenuation);
            const float f_emit = std::max(0.0f, dot(v3(light.emit_normal), neg(in.l)));  // emitter cosine
            add_contribution(acc, setup, m, n, view, in.l, sample_radiance, in.f_rad * f_emit);
          }
        }
        break;
      }
    }
  }
  glm::vec3 out;
  for (int c = 0; c < 3; ++c) out[c] = (m.emission[c] + m.ka[c] * setup.ambient[c]) + acc[c];  // I = e + ka Ia + sum
  return out;
}

}  // namespace clshade::ref
