// The reference shading on its own: the contract's Phong equation against values computed by hand
// (ambient, diffuse at known angles, Phong vs Blinn-Phong highlights, attenuation, spot cone, area
// light as k*k point lights, emission, sums of lights).
#include <gtest/gtest.h>

#include <cmath>

#include "render/scene/frame_setup.h"
#include "render/ref/reference.h"

namespace clshade {
namespace {

constexpr double kPi = 3.14159265358979323846;

MaterialSetup material(float kd, float ks, float ka, float shininess) {
  MaterialSetup m{};
  for (int c = 0; c < 3; ++c) {
    m.kd[c] = kd;
    m.ks[c] = ks;
    m.ka[c] = ka;
    m.emission[c] = 0;
  }
  m.shininess = shininess;
  m.double_sided = false;
  return m;
}

void set3(float out[3], float x, float y, float z) {
  out[0] = x;
  out[1] = y;
  out[2] = z;
}

LightSetup light(LightType type) {
  LightSetup l{};
  l.type = type;
  set3(l.radiance, 1, 1, 1);
  set3(l.attenuation, 1, 0, 0);
  set3(l.direction, 0, 0, -1);
  l.cos_cutoff = 0;
  l.samples = 1;
  return l;
}

// Surface at the origin, normal +z, eye on the +z axis at distance 10.
FrameSetup setup_with(std::vector<LightSetup> lights, ShadingMode mode = ShadingMode::phong) {
  FrameSetup s;
  s.shading = mode;
  set3(s.eye, 0, 0, 10);
  set3(s.ambient, 0, 0, 0);
  s.lights = std::move(lights);
  return s;
}

const glm::vec3 kN(0, 0, 1), kP(0, 0, 0);

TEST(RefShade, AmbientOnlyWhereTheLightIsBehind) {
  LightSetup l = light(LightType::directional);
  set3(l.direction, 0, 0, 1);  // travels +z: arrives from behind the surface (N.L = -1)
  FrameSetup s = setup_with({l});
  set3(s.ambient, 0.5f, 0.25f, 2.0f);
  const glm::vec3 c = ref::shade_sample(s, material(0.7f, 0.2f, 0.1f, 32), kN, kP);
  EXPECT_FLOAT_EQ(c.x, 0.05f);
  EXPECT_FLOAT_EQ(c.y, 0.025f);
  EXPECT_FLOAT_EQ(c.z, 0.2f);
}

TEST(RefShade, DiffuseFollowsTheCosineAtKnownAngles) {
  for (double deg : {0.0, 30.0, 60.0, 89.0}) {
    LightSetup l = light(LightType::directional);
    const double a = deg * kPi / 180;
    set3(l.direction, static_cast<float>(-std::sin(a)), 0, static_cast<float>(-std::cos(a)));  // L at `deg` from N
    const glm::vec3 c = ref::shade_sample(setup_with({l}), material(0.8f, 0, 0, 1), kN, kP);
    EXPECT_NEAR(c.x, 0.8 * std::cos(a), 1e-6) << deg << " degrees";
  }
}

TEST(RefShade, PhongAndBlinnPhongHighlights) {
  // L at 45 degrees in the xz plane; V straight up (+z). R = 2(N.L)N - L = (-sin45, 0, cos45)... the
  // mirror of L is at -45 degrees, so R.V = cos45; H = normalize(L + V) is at 22.5 degrees: N.H = cos22.5.
  LightSetup l = light(LightType::directional);
  const double a = kPi / 4;
  set3(l.direction, static_cast<float>(-std::sin(a)), 0, static_cast<float>(-std::cos(a)));
  const MaterialSetup m = material(0, 1, 0, 8);
  const glm::vec3 phong = ref::shade_sample(setup_with({l}, ShadingMode::phong), m, kN, kP);
  const glm::vec3 blinn = ref::shade_sample(setup_with({l}, ShadingMode::blinn_phong), m, kN, kP);
  EXPECT_NEAR(phong.x, std::pow(std::cos(a), 8), 1e-5);
  EXPECT_NEAR(blinn.x, std::pow(std::cos(a / 2), 8), 1e-5);
  EXPECT_GT(blinn.x, phong.x);  // Blinn-Phong's highlight is wider for the same exponent
}

TEST(RefShade, ShininessZeroGivesFullSpecular) {
  LightSetup l = light(LightType::directional);
  set3(l.direction, -0.6f, 0, -0.8f);
  const glm::vec3 c = ref::shade_sample(setup_with({l}), material(0, 0.5f, 0, 0), kN, kP);
  EXPECT_FLOAT_EQ(c.x, 0.5f);  // x^0 = 1
}

TEST(RefShade, RadialAttenuation) {
  // Point light 2 units above the surface: f_rad = 1/(a0 + a1*2 + a2*4).
  struct Case {
    float a0, a1, a2;
  };
  for (Case k : {Case{1, 0, 0}, Case{1, 0.5f, 0}, Case{0.5f, 0.25f, 0.125f}, Case{0, 0, 1}}) {
    LightSetup l = light(LightType::point);
    set3(l.position, 0, 0, 2);
    set3(l.attenuation, k.a0, k.a1, k.a2);
    const glm::vec3 c = ref::shade_sample(setup_with({l}), material(1, 0, 0, 1), kN, kP);
    EXPECT_NEAR(c.x, 1.0 / (k.a0 + 2 * k.a1 + 4 * k.a2), 1e-6);
  }
}

TEST(RefShade, SpotConeExponentAndCutoff) {
  // Spot at (0,0,4) pointing down -z, tilted by moving the sample: alpha = atan(x / 4).
  LightSetup l = light(LightType::spot);
  set3(l.position, 0, 0, 4);
  l.exponent = 10;
  l.cos_cutoff = static_cast<float>(std::cos(30 * kPi / 180));
  const MaterialSetup m = material(1, 0, 0, 1);
  for (double x : {0.0, 1.0, 2.0, 2.4}) {  // alpha = 0, 14.0, 26.6, 31.0 degrees
    const double alpha = std::atan(x / 4);
    const glm::vec3 c = ref::shade_sample(setup_with({l}), m, kN, {static_cast<float>(x), 0, 0});
    const double ndl = std::cos(alpha);  // the surface normal is the cone axis reversed
    const double expected = alpha > 30 * kPi / 180 ? 0.0 : std::pow(std::cos(alpha), 10) * ndl;
    EXPECT_NEAR(c.x, expected, 1e-5) << "x = " << x;
  }
}

TEST(RefShade, SpotWithExponentZeroIsAHardCone) {
  LightSetup l = light(LightType::spot);
  set3(l.position, 0, 0, 1);
  l.exponent = 0;
  l.cos_cutoff = static_cast<float>(std::cos(45 * kPi / 180));
  const MaterialSetup m = material(1, 0, 0, 1);
  const glm::vec3 in = ref::shade_sample(setup_with({l}), m, kN, {0.9f, 0, 0});   // alpha 42 deg
  const glm::vec3 out = ref::shade_sample(setup_with({l}), m, kN, {1.1f, 0, 0});  // alpha 47.7 deg
  EXPECT_NEAR(in.x, 1 / std::sqrt(1.81), 1e-6);  // f_ang = 1, N.L = cos(alpha)
  EXPECT_EQ(out.x, 0.0f);
}

TEST(RefShade, AreaLightEqualsItsPointSamplesWithEmitterCosine) {
  // A 2x1 area light above the surface, facing down (u x v = -z), k = 3: equal to 9 point lights at
  // the sample positions with radiance/9, each times f_emit = max(0, n_e . (-L)).
  LightSetup area = light(LightType::area);
  set3(area.position, 0.3f, -0.2f, 3);
  set3(area.u, 2, 0, 0);
  set3(area.v, 0, -1, 0);  // u x v = (0,0,-2): emits downwards
  set3(area.emit_normal, 0, 0, -1);
  set3(area.radiance, 9, 9, 9);
  set3(area.attenuation, 1, 0.1f, 0.05f);
  area.samples = 3;
  const MaterialSetup m = material(0.6f, 0.4f, 0, 16);
  const glm::vec3 p(0.5f, 0.7f, 0);
  const glm::vec3 c = ref::shade_sample(setup_with({area}), m, kN, p);

  double expected = 0;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      const double fu = (a + 0.5) / 3 - 0.5, fv = (b + 0.5) / 3 - 0.5;
      const double sx = 0.3 + fu * 2, sy = -0.2 - fv * 1, sz = 3;
      double lx = sx - p.x, ly = sy - p.y, lz = sz - p.z;
      const double d = std::sqrt(lx * lx + ly * ly + lz * lz);
      lx /= d, ly /= d, lz /= d;
      const double f_emit = std::max(0.0, lz);  // n_e . (-L) with n_e = (0,0,-1)
      const double f_rad = 1 / (1 + 0.1 * d + 0.05 * d * d);
      const double ndl = lz;
      // Phong specular: R = 2(N.L)N - L, V = normalize(eye - P).
      const double rx = -lx, ry = -ly, rz = 2 * ndl * 1 - lz;
      double vx = -p.x, vy = -p.y, vz = 10;
      const double vl = std::sqrt(vx * vx + vy * vy + vz * vz);
      vx /= vl, vy /= vl, vz /= vl;
      const double rv = std::max(0.0, rx * vx + ry * vy + rz * vz);
      expected += f_rad * f_emit * (0.6 * 1 * ndl + 0.4 * 1 * std::pow(rv, 16));  // radiance 9 / 9
    }
  EXPECT_NEAR(c.x, expected, 1e-5);

  // Seen from behind (the light faces away): nothing.
  set3(area.emit_normal, 0, 0, 1);
  EXPECT_EQ(ref::shade_sample(setup_with({area}), m, kN, p).x, 0.0f);
}

TEST(RefShade, EmissionAndAmbientAddWithoutLights) {
  FrameSetup s = setup_with({});
  set3(s.ambient, 1, 2, 3);
  MaterialSetup m = material(0.5f, 0.5f, 0.25f, 4);
  set3(m.emission, 0.5f, 0, 1.5f);
  const glm::vec3 c = ref::shade_sample(s, m, kN, kP);
  EXPECT_FLOAT_EQ(c.x, 0.75f);
  EXPECT_FLOAT_EQ(c.y, 0.5f);
  EXPECT_FLOAT_EQ(c.z, 2.25f);
}

// Recipe 9's per-pixel material (ref::with_albedo): kd becomes the albedo a, ka becomes ka * (a / kd)
// per channel, and stays ka where kd is 0 or that value is past float (so its product with an
// ambient of 0 is still 0, not NaN).
TEST(RefShade, AlbedoScalesKaWithKd) {
  MaterialSetup m{};
  m.ka[0] = 0.5f, m.kd[0] = 0.25f;   // a = 1: ka 0.5 * 4 = 2
  m.ka[1] = 0.5f, m.kd[1] = 0.0f;    // kd 0: ka as it is
  m.ka[2] = 1e30f, m.kd[2] = 1e-30f;  // a / kd = 1e30, ka * that = inf: ka as it is
  const float a[3] = {1.0f, 0.75f, 1.0f};
  const MaterialSetup w = ref::with_albedo(m, a);
  EXPECT_EQ(w.kd[0], 1.0f);
  EXPECT_EQ(w.kd[1], 0.75f);
  EXPECT_EQ(w.kd[2], 1.0f);
  EXPECT_EQ(w.ka[0], 2.0f);
  EXPECT_EQ(w.ka[1], 0.5f);
  EXPECT_EQ(w.ka[2], 1e30f);
  const float same[3] = {0.25f, 0.0f, 1e-30f};  // a = kd: ka exactly as it was
  const MaterialSetup s = ref::with_albedo(m, same);
  for (int c = 0; c < 3; ++c) EXPECT_EQ(s.ka[c], m.ka[c]) << c;
}

TEST(RefShade, SeveralLightsSum) {
  LightSetup a = light(LightType::point), b = light(LightType::directional), c = light(LightType::spot);
  set3(a.position, 1, 2, 3);
  set3(a.radiance, 0.5f, 1, 2);
  set3(b.direction, 0.3f, -0.1f, -0.948683f);
  set3(c.position, -1, 0, 2);
  set3(c.direction, 0.447214f, 0, -0.894427f);
  c.exponent = 3;
  c.cos_cutoff = 0.5f;
  const MaterialSetup m = material(0.7f, 0.3f, 0.1f, 20);
  const glm::vec3 p(0.2f, -0.1f, 0);
  const glm::vec3 sum = ref::shade_sample(setup_with({a, b, c}), m, kN, p);
  const glm::vec3 parts = ref::shade_sample(setup_with({a}), m, kN, p) + ref::shade_sample(setup_with({b}), m, kN, p) +
                          ref::shade_sample(setup_with({c}), m, kN, p);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(sum[k], parts[k], 1e-6);
  EXPECT_GT(sum.x, 0.1f);
}

TEST(RefShade, ZeroNormalGetsNoDirectLight) {
  LightSetup l = light(LightType::directional);
  const glm::vec3 c = ref::shade_sample(setup_with({l}), material(1, 1, 0, 1), glm::vec3(0), kP);
  EXPECT_EQ(c.x, 0.0f);
}

TEST(RefShade, EmitterAtTheShadedPointAddsNothing) {
  // d == 0: L = (0,0,0), the light adds nothing; the ambient term is all that is left.
  LightSetup l = light(LightType::point);
  set3(l.position, 0, 0, 0);
  FrameSetup s = setup_with({l});
  set3(s.ambient, 1, 1, 1);
  const glm::vec3 c = ref::shade_sample(s, material(1, 1, 0.25f, 8), kN, kP);
  EXPECT_EQ(c.x, 0.25f);
  // The same light 1 unit above: N.L = 1, R.V = 1, f_rad = 1: kd + ks + ambient.
  set3(s.lights[0].position, 0, 0, 1);
  EXPECT_NEAR(ref::shade_sample(s, material(1, 1, 0.25f, 8), kN, kP).x, 2.25, 1e-6);
}

TEST(RefShade, PhongRvFromNvAndLvAtKnownAngles) {
  // R.V = 2(N.L)(N.V) - L.V. L at 60 degrees from N in the xz plane, V at 30 degrees on the other
  // side: R is L mirrored (60 degrees on V's side), so R.V = cos(30 deg); kd = 0, ks = 1, n = 1.
  const double a = 60 * kPi / 180, b = 30 * kPi / 180;
  LightSetup l = light(LightType::directional);
  set3(l.direction, static_cast<float>(-std::sin(a)), 0, static_cast<float>(-std::cos(a)));  // L = -dir
  FrameSetup s = setup_with({l});
  set3(s.eye, static_cast<float>(-10 * std::sin(b)), 0, static_cast<float>(10 * std::cos(b)));
  const glm::vec3 c = ref::shade_sample(s, material(0, 1, 0, 1), kN, kP);
  EXPECT_NEAR(c.x, std::cos(a - b), 1e-6);
}

}  // namespace
}  // namespace clshade
