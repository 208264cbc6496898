// Lighting (recipe section 9) on SW samples at once as explicit vectors (PoCL's work-item loop
// vectorizer gives up on a light loop): every light type, every mode, any light count. Included in
// the raster and shade programs. CPU twin: render/ref/shade.cpp.
#pragma OPENCL FP_CONTRACT OFF

typedef struct {
  vfloat x, y, z;
} V3;

// One material as uniform scalars: a shading pass covers the lanes of one material.
typedef struct {
  float ka[3], kd[3], ks[3], em[3];
  float shininess;
} Mat;

INLINE vfloat dot3(V3 a, V3 b) { return (a.x * b.x + a.y * b.y) + a.z * b.z; }

// normalize() for shading directions (V, L, H), recipe section 9: one division and three
// multiplications by 1/len (the divider bounds this kernel); (0,0,0) for a zero vector. The G-buffer
// normal (recipe section 8) divides each component instead.
INLINE V3 normalize3(V3 v) {
  vfloat len = sqrt(dot3(v, v));
  vint zero = len == 0.0f;
  vfloat inv = 1.0f / len;
  V3 r;
  r.x = select(v.x * inv, (vfloat)(0.0f), zero);
  r.y = select(v.y * inv, (vfloat)(0.0f), zero);
  r.z = select(v.z * inv, (vfloat)(0.0f), zero);
  return r;
}

// ln(x) for finite x > 0 (subnormals included); Cephes-style polynomial, about 1 ulp.
INLINE vfloat log_pos(vfloat x) {
  vint sub = x < 1.17549435e-38f;
  x = select(x, x * 33554432.0f, sub);              // 2^25 lifts subnormals to normals
  vint ix = as_vint(x);
  vint e = ((ix >> 23) & 0xff) - 126;               // x = m * 2^e, m in [0.5, 1)
  e = select(e, e - 25, sub);
  vfloat m = as_vfloat((ix & 0x007fffff) | 0x3f000000);
  vint small = m < 0.70710678f;                     // m in [sqrt(1/2), sqrt(2)) after the shift
  e = select(e, e - 1, small);
  vfloat f = select(m - 1.0f, (m + m) - 1.0f, small);
  vfloat z = f * f;
  vfloat y = 7.0376836292e-2f;
  y = y * f - 1.1514610310e-1f;
  y = y * f + 1.1676998740e-1f;
  y = y * f - 1.2420140846e-1f;
  y = y * f + 1.4249322787e-1f;
  y = y * f - 1.6668057665e-1f;
  y = y * f + 2.0000714765e-1f;
  y = y * f - 2.4999993993e-1f;
  y = y * f + 3.3333331174e-1f;
  y = (y * f) * z;
  vfloat fe = convert_vfloat(e);
  y = y + fe * -2.12194440e-4f;
  y = y - 0.5f * z;
  return (f + y) + fe * 0.693359375f;
}

// e^x for x <= 88 (results below ~1e-38 flush to 0); Cephes-style polynomial, about 1 ulp.
INLINE vfloat exp_le88(vfloat x) {
  vint tiny = x < -87.0f;
  x = clamp(x, -87.0f, 88.0f);
  vfloat k = floor(x * 1.44269504088896341f + 0.5f);
  x = x - k * 0.693359375f;
  x = x - k * -2.12194440e-4f;
  vfloat z = x * x;
  vfloat y = 1.9875691500e-4f;
  y = y * x + 1.3981999507e-3f;
  y = y * x + 8.3334519073e-3f;
  y = y * x + 4.1665795894e-2f;
  y = y * x + 1.6666665459e-1f;
  y = y * x + 5.0000001201e-1f;
  y = (y * z + x) + 1.0f;
  vfloat scale = as_vfloat((convert_vint(k) + 127) << 23);   // 2^k, k in [-126, 127]
  return select(y * scale, (vfloat)(0.0f), tiny);
}

// x^n for x >= 0 and a uniform n >= 0, with x^0 = 1 (also 0^0) and 0^n = 0. Integer n <= 128 by
// binary powering (relative error below n/2 ulp); otherwise exp(n ln x) (about |n ln x| ulp).
// libm's powf is correctly rounded or nearly so: the colour tolerance covers the difference.
INLINE vfloat pow_uniform(vfloat x, float n) {
  if (n == 0.0f) return (vfloat)(1.0f);
  if (n <= 128.0f && n == floor(n)) {
    // r = product of x^(2^i) over the set bits i of n, lowest first; the first factor is taken as
    // is (no multiplication by 1). Two tight loops: one branch per squaring.
    uint e = (uint)n;
    vfloat b = x;
    for (; (e & 1u) == 0u; e >>= 1) b = b * b;
    vfloat r = b;
    for (e >>= 1; e != 0u; e >>= 1) {
      b = b * b;
      if (e & 1u) r = r * b;
    }
    return r;
  }
  vint xz = x <= 0.0f;
  vfloat r = exp_le88(n * log_pos(select(x, (vfloat)(1.0f), xz)));
  return select(r, (vfloat)(0.0f), xz);
}

// Adds one emitter's diffuse and specular weights (recipe section 9): *wd += f * ndl, *ws += f * S
// on the lanes in `lit` where ndl > 0, with S = pow(max(base, 0), shininess): base = rv (R.V, the
// caller's, for phong and flat) or N.H with H = normalize(L + V) (blinn_phong; L: the unit direction
// to the emitter, not read otherwise). Returns whether a lane took them.
INLINE int add_weights(int mode, V3 n, V3 v, V3 l, vfloat ndl, vfloat rv, vfloat f, float shininess, vint lit,
                       vfloat* wd, vfloat* ws) {
  lit = lit & (ndl > 0.0f);
  if (!vany(lit)) return 0;
  vfloat base = rv;
  if (mode == SHADE_BLINN) {
    V3 h;
    h.x = l.x + v.x;
    h.y = l.y + v.y;
    h.z = l.z + v.z;
    h = normalize3(h);
    base = dot3(n, h);
  }
  vfloat s = pow_uniform(fmax(base, 0.0f), shininess);
  *wd += select((vfloat)(0.0f), f * ndl, lit);
  *ws += select((vfloat)(0.0f), f * s, lit);
  return 1;
}

// Point emitter at lp: spot with its cone (spot != 0), area sample with the emitter cosine (area != 0).
// Every cosine is a dot product with the unnormalized Lv times 1/d (recipe 9), so L itself is formed
// only for blinn_phong's H: three fewer vectors live on the hot path.
INLINE int add_point(int mode, V3 n, V3 p, V3 v, vfloat ndv, const global LightParams* L, float lpx, float lpy,
                     float lpz, float shininess, int spot, int area, vint lit, vfloat* wd, vfloat* ws) {
  V3 lv;
  lv.x = lpx - p.x;
  lv.y = lpy - p.y;
  lv.z = lpz - p.z;
  // ndl = dot(N, Lv) * (1/d) > 0 exactly where dot(N, Lv) > 0 (1/d > 0): a chunk whose lanes all face
  // away from the emitter stops here, before the root and the divisions, with the recipe's nothing.
  // Where d == 0 (the emitter on the shaded point) dot(N, Lv) is 0: nothing either, as the recipe's
  // L = 0 gives; on the other lanes' way below, 1/d = inf makes that lane's cosines NaN, which every
  // test (>, >=) reads as unlit and fmax as 0.
  const vfloat nlv = dot3(n, lv);
  lit = lit & (nlv > 0.0f);
  if (!vany(lit)) return 0;
  vfloat d = sqrt(dot3(lv, lv));
  vfloat inv_d = 1.0f / d;
  vfloat f = 1.0f / ((L->attenuation[0] + L->attenuation[1] * d) + L->attenuation[2] * (d * d));
  // dot(a, -Lv) == -dot(a, Lv) bit for bit (negation is exact and rounding symmetric): one negation.
  if (spot) {
    vfloat ca = -((L->direction[0] * lv.x + L->direction[1] * lv.y) + L->direction[2] * lv.z) * inv_d;
    lit = lit & (ca >= L->cos_cutoff);
    if (!vany(lit)) return 0;
    if (L->exponent != 0.0f) f = f * pow_uniform(fmax(ca, 0.0f), L->exponent);
  }
  if (area)
    f = f * fmax(-((L->emit_normal[0] * lv.x + L->emit_normal[1] * lv.y) + L->emit_normal[2] * lv.z) * inv_d, 0.0f);
  V3 l = lv;
  vfloat rv = (vfloat)(0.0f);
  if (mode == SHADE_BLINN) {
    l.x = lv.x * inv_d;
    l.y = lv.y * inv_d;
    l.z = lv.z * inv_d;
  } else {
    rv = ((2.0f * nlv) * ndv - dot3(lv, v)) * inv_d;  // R.V = (2(N.Lv)(N.V) - Lv.V) / d
  }
  return add_weights(mode, n, v, l, nlv * inv_d, rv, f, shininess, lit, wd, ws);
}

// colour = (emission + ka * ambient) + sum over the lights (in order) of kd*I*wd + ks*I*ws, the
// light's weights summed over its samples in order, for the lanes in `lit` of one material. With
// `tinted`, kd and ka are per lane (*kdv: the material's kd times the texture and vertex colour, or
// a relit G-buffer's albedo; *kav: ambient_of's ka for it); else the material's m->kd, m->ka.
INLINE V3 shade_sample(const global FrameParams* fp, const global LightParams* lights, V3 n, V3 p, const Mat* m,
                      const V3* kdv, const V3* kav, int tinted, vint lit) {
  int mode = fp->shading;
  V3 v;
  v.x = fp->eye[0] - p.x;
  v.y = fp->eye[1] - p.y;
  v.z = fp->eye[2] - p.z;
  v = normalize3(v);
  const vfloat ndv = dot3(n, v);
  V3 acc;
  acc.x = acc.y = acc.z = (vfloat)(0.0f);
  // After the light_count records: per area light (in order) {radiance / (k*k), 0} and its k*k
  // sample positions {x, y, z, 0} (render/cl/pack.cpp, light_samples).
  const global float* samples = (const global float*)(lights + fp->light_count);
  for (uint li = 0; li < fp->light_count; ++li) {
    const global LightParams* L = lights + li;
    const global float* radiance = L->radiance;
    vfloat wd = (vfloat)(0.0f), ws = (vfloat)(0.0f);
    int any = 0;
    if (L->type == LIGHT_DIRECTIONAL) {
      V3 l;
      l.x = (vfloat)(-L->direction[0]);
      l.y = (vfloat)(-L->direction[1]);
      l.z = (vfloat)(-L->direction[2]);
      const vfloat ndl = dot3(n, l);
      const vfloat rv = (2.0f * ndl) * ndv - dot3(l, v);  // R.V = 2(N.L)(N.V) - L.V
      any = add_weights(mode, n, v, l, ndl, rv, (vfloat)(1.0f), m->shininess, lit, &wd, &ws);
    } else if (L->type == LIGHT_AREA) {
      // The host computed the sample radiance and the k*k sample positions (same float steps as
      // the reference: radiance / (k*k); (position + fu*u) + fv*v, fu = ((float)a + 0.5f) / k - 0.5f
      // for a = 0..k-1 outer, fv likewise for b inner): no scalar divisions per shaded row.
      const int k = max(L->samples, 1), count = k * k;
      radiance = samples;
      samples += 4;
      for (int q = 0; q < count; ++q, samples += 4)
        any |= add_point(mode, n, p, v, ndv, L, samples[0], samples[1], samples[2], m->shininess, 0, 1, lit, &wd, &ws);
    } else {
      any = add_point(mode, n, p, v, ndv, L, L->position[0], L->position[1], L->position[2], m->shininess,
                      L->type == LIGHT_SPOT, 0, lit, &wd, &ws);
    }
    if (!any) continue;  // wd = ws = 0 on every lane: the sum would add +0
    const float ksi[3] = {m->ks[0] * radiance[0], m->ks[1] * radiance[1], m->ks[2] * radiance[2]};
    if (tinted) {
      acc.x += (kdv->x * radiance[0]) * wd + ksi[0] * ws;
      acc.y += (kdv->y * radiance[1]) * wd + ksi[1] * ws;
      acc.z += (kdv->z * radiance[2]) * wd + ksi[2] * ws;
    } else {
      acc.x += (m->kd[0] * radiance[0]) * wd + ksi[0] * ws;
      acc.y += (m->kd[1] * radiance[1]) * wd + ksi[1] * ws;
      acc.z += (m->kd[2] * radiance[2]) * wd + ksi[2] * ws;
    }
  }
  V3 c;
  if (tinted) {
    c.x = (m->em[0] + kav->x * fp->ambient[0]) + acc.x;
    c.y = (m->em[1] + kav->y * fp->ambient[1]) + acc.y;
    c.z = (m->em[2] + kav->z * fp->ambient[2]) + acc.z;
  } else {
    c.x = (m->em[0] + m->ka[0] * fp->ambient[0]) + acc.x;
    c.y = (m->em[1] + m->ka[1] * fp->ambient[1]) + acc.y;
    c.z = (m->em[2] + m->ka[2] * fp->ambient[2]) + acc.z;
  }
  return c;
}

// Recipe 9's ambient reflectance of one channel where kd is per lane (a: kd times the multiplier,
// or a relit G-buffer's albedo): ka * (a / kd), ka as it is where kd is 0 or that value is not
// finite (render/ref/shade.cpp with_albedo), so ambient light shows the texture and vertex colours
// as diffuse light does. Where the channel's ambient light is 0 the term is 0 either way (the value
// is finite): no division.
INLINE vfloat ambient_channel(vfloat a, float kd, float ka, float ambient) {
  if (ambient == 0.0f || !(kd > 0.0f)) return (vfloat)(ka);
  const vfloat k = ka * (a / kd);
  return select((vfloat)(ka), k, fabs(k) < (vfloat)(INFINITY));  // NaN compares false
}

INLINE V3 ambient_of(const global FrameParams* fp, const Mat* m, const V3* kdv) {
  V3 a;
  a.x = ambient_channel(kdv->x, m->kd[0], m->ka[0], fp->ambient[0]);
  a.y = ambient_channel(kdv->y, m->kd[1], m->ka[1], fp->ambient[1]);
  a.z = ambient_channel(kdv->z, m->kd[2], m->ka[2], fp->ambient[2]);
  return a;
}

// The smallest of v's lanes: Clang's reduction (a few shuffles and mins), else a loop.
#if defined(__has_builtin)
#if __has_builtin(__builtin_reduce_min)
#define CLSHADE_REDUCE_MIN 1
#endif
#endif
INLINE uint min_lane(vuint v) {
#ifdef CLSHADE_REDUCE_MIN
  return __builtin_reduce_min(v);
#else
  uint l[SW], m;
  VSTORE(v, 0, l);
  m = l[0];
  for (int i = 1; i < SW; ++i) m = min(m, l[i]);
  return m;
#endif
}

INLINE Mat load_material(const global MaterialParams* mp) {
  Mat m;
  for (int c = 0; c < 3; ++c) {
    m.ka[c] = mp->ka[c];
    m.kd[c] = mp->kd[c];
    m.ks[c] = mp->ks[c];
    m.em[c] = mp->emission[c];
  }
  m.shininess = mp->shininess;
  return m;
}

// One material's pass of shade_chunk: albedo and (unless gouraud) lit colour for `lanes`. With
// `tinted` 1, kd is the material's times the per-pixel multiplier `tint` (the interpolated vertex
// colour; exactly 1 for objects without colours, and kd * 1 == kd); with 2, `tint` is kd itself (a
// relit G-buffer's albedo replaces the material's kd).
INLINE void shade_material(const global FrameParams* fp, const global MaterialParams* mp,
                           const global LightParams* lights, V3 n, V3 p, V3 tint, int tinted, vint lanes, int gouraud,
                           V3* col, V3* alb) {
  V3 kdv;
  if (tinted == 2) {
    kdv = tint;
  } else if (tinted) {
    kdv.x = mp->kd[0] * tint.x;
    kdv.y = mp->kd[1] * tint.y;
    kdv.z = mp->kd[2] * tint.z;
  } else {
    kdv.x = (vfloat)(mp->kd[0]);
    kdv.y = (vfloat)(mp->kd[1]);
    kdv.z = (vfloat)(mp->kd[2]);
  }
  alb->x = select(alb->x, kdv.x, lanes);
  alb->y = select(alb->y, kdv.y, lanes);
  alb->z = select(alb->z, kdv.z, lanes);
  if (!gouraud && (fp->want & WANT_RGBA)) {
    Mat m = load_material(mp);
    const V3 kav = tinted ? ambient_of(fp, &m, &kdv) : kdv;  // (unread untinted)
    V3 c = shade_sample(fp, lights, n, p, &m, &kdv, &kav, tinted, lanes);
    col->x = select(col->x, c.x, lanes);
    col->y = select(col->y, c.y, lanes);
    col->z = select(col->z, c.z, lanes);
  }
}

// Shades SW pixels: per lane object ids (ID_EMPTY = uncovered) and material indices (`mat`, valid
// where covered: the object's, or its triangle's entry of the object's table), G-buffer normal /
// position, and for gouraud the interpolated colour; with `tinted` (frames with vertex colours) the
// kd multiplier per pixel. One lighting pass per distinct material among the lanes (usually one).
// Returns the colour (background where uncovered, alpha 1 where covered) in *rgb / *alpha and the
// albedo (0 where uncovered).
INLINE void shade_chunk(const global FrameParams* fp, const global MaterialParams* materials,
                        const global LightParams* lights, vuint obj, vuint mat, V3 n, V3 p, V3 gouraud_col, V3 tint,
                        int tinted, V3* rgb, vfloat* alpha, V3* alb) {
  vint cov = obj != (vuint)(ID_EMPTY);
  V3 col;
  col.x = col.y = col.z = (vfloat)(0.0f);
  alb->x = alb->y = alb->z = (vfloat)(0.0f);
  if (vany(cov)) {
    mat = select((vuint)(ID_EMPTY), mat, cov);
    int gouraud = fp->shading == SHADE_GOURAUD;
    if (gouraud) col = gouraud_col;
    // Usually every covered lane shows the same material: one pass over all of them, without the
    // per-lane search (the passes' lanes are the same either way, and a lane's colour does not
    // depend on the other lanes). m0: a covered lane's material (uncovered lanes hold ID_EMPTY).
    const uint m0 = min_lane(mat);
    if (!vany(cov & (mat != (vuint)(m0)))) {
      shade_material(fp, materials + m0, lights, n, p, tint, tinted, cov, gouraud, &col, alb);
    } else {
      uint ml[SW] __attribute__((aligned(64)));
      *(vuint*)ml = mat;  // aligned: one vector store (VSTORE's is split in PoCL's code)
      vint pending = cov;
      for (int l = 0; l < SW && vany(pending); ++l) {
        if (ml[l] == ID_EMPTY) continue;
        vint lanes = pending & (mat == (vuint)(ml[l]));
        if (!vany(lanes)) continue;
        pending = pending & ~lanes;
        shade_material(fp, materials + ml[l], lights, n, p, tint, tinted, lanes, gouraud, &col, alb);
      }
    }
  }
  rgb->x = select((vfloat)(fp->background[0]), col.x, cov);
  rgb->y = select((vfloat)(fp->background[1]), col.y, cov);
  rgb->z = select((vfloat)(fp->background[2]), col.z, cov);
  *alpha = select((vfloat)(fp->background[3]), (vfloat)(1.0f), cov);
}
