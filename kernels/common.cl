// Shared layouts, constants and small helpers of every clshade kernel (prepended to each program).
// Host mirrors: render/cl/layouts.h (static_asserts on sizes and offsets). Numeric rules: docs/recipe.md.
#pragma OPENCL FP_CONTRACT OFF
// clang's -Wpsabi ("AVX vector argument of type float16 without avx512f enabled changes the ABI"),
// a warning per float16 / int16 argument on an AVX2 CPU (~150 a program on PoCL: stderr's "N warnings
// generated." on every cold build). A program is one module and PoCL's builtins are compiled for the
// same target, so no call crosses an ABI boundary: the warning says nothing about these kernels.
// Only that warning is off; a device compiler without clang ignores the pragma (OpenCL C 6.10).
#ifdef __clang__
#pragma clang diagnostic ignored "-Wpsabi"
#endif

// ---- Constants (mirrored in render/cl/layouts.h) ----
#define TILE 16                 // screen tile side in pixels (binning and raster unit)
#define CW 8                    // chunk width: pixels per vector operation in the tile kernels
#define SW 16                   // shading width: pixels (or vertices) per vector in lighting.cl (== TILE)
#define SUBPIXEL 256            // 1 << kSubpixelBits
#define GUARD_BAND 128.0f       // kGuardBand
#define MAX_SAMPLE_GRID 4       // anti-aliasing: k of the k x k colour sample grid, at most (recipe 10)
#define KEY_EMPTY 0xFFFFFFFFu   // raster: key of an uncovered pixel
#define REC_EMPTY 0xFFFFFFFFu   // vis plane: record of an uncovered pixel
#define KEY_DEAD 0xFFFFFFFFu    // record key of a dropped triangle
#define KEY_CLIP 0xFFFFFFFEu    // record key of a triangle that needs clipping (clip kernel redoes it)
#define ID_EMPTY 0xFFFFFFFFu    // object id of an uncovered pixel
#define BACK_FACE 0x80000000u   // bit in a record's info word: drawn back face

// Shading modes (ShadingMode) and light types (LightType), same order as render/scene/scene.h.
#define SHADE_PHONG 0
#define SHADE_BLINN 1
#define SHADE_GOURAUD 2
#define SHADE_FLAT 3
#define LIGHT_POINT 0
#define LIGHT_DIRECTIONAL 1
#define LIGHT_SPOT 2
#define LIGHT_AREA 3

// Vertex flag bits (per transformed vertex).
#define VF_OUTSIDE 0x3Fu        // bit k: d < 0 for clip plane k (near, far, left, right, bottom, top)
#define VF_NONFINITE 0x40u      // a clip coordinate is NaN or infinite
#define VF_WINDOW 0x80u         // inside every plane and w > 0: X, Y, zn, rw are valid

// Per-vertex records (AoS: a tile kernel gathers three vertices per triangle, so each vertex's
// data for one stage sits in one cache line). Clip vertices are appended after vertex_count.
//   vraster: uint4  {X, Y (int, 1/256 pixel), zn (float bits), flags (VF_*)}   binning, raster
//   vattr:   float8 {rw = 1/q.w, ze, P.x, P.y, P.z, n.x, n.y, n.z}             resolve, shading
//   vcolor:  float8 {front r, g, b, back r, g, b, 0, 0}                       gouraud only
//   vclip:   float4 {q.x, q.y, q.z, q.w}                                       clipping
//   vtint:   float4 {r, g, b, 0}: the mesh's vertex colour                    objects with colours only
//   vuv:     float2 {u, v}: the mesh's texture coordinates                    objects with uvs, frames with textures
#define VA_RW 0
#define VA_ZE 1
#define VA_P 2        // P.x at 2, P.y at 3, P.z at 4
#define VA_N 5        // n.x at 5, n.y at 6, n.z at 7 (world normal, not normalized)

// Triangle records: uint8 {v0, v1, v2, key, info, inv_area (float bits), box x, box y}, the vertices
// of the rasterized (area2 > 0) triangle and its candidate pixel box (x0 | x1 << 16, y0 | y1 << 16;
// pixel coordinates < 16384). Record t < triangle_count is triangle t unclipped (or KEY_DEAD /
// KEY_CLIP); clipped fans are appended after triangle_count. Flat mode: a float4 normal per record.
#define REC_V0 0
#define REC_V1 1
#define REC_V2 2
#define REC_KEY 3     // (triangle << 3) | fan index; KEY_DEAD / KEY_CLIP
#define REC_INFO 4    // object index | BACK_FACE
#define REC_INV_AREA 5
#define REC_BOX_X 6
#define REC_BOX_Y 7

// G-buffer planes (one buffer per band, plane p at p * plane_stride). Tile-major: the 256 pixels of a
// tile are contiguous (row by row), tiles in band order (band_tile_base). Writing a tile's rows
// into row-major planes (16 lines 7.5 KiB apart) ran at ~4.5 GB/s here; contiguous tiles stream.
#define GP_VIS 0      // uint: winning record index (REC_EMPTY where uncovered)
#define GP_ZE 1       // eye depth, +inf where empty
#define GP_NX 2       // unit normal used for shading
#define GP_NY 3
#define GP_NZ 4
#define GP_PX 5       // world position
#define GP_PY 6
#define GP_PZ 7
#define GP_OBJ 8      // uint: object index, ID_EMPTY where empty
#define GP_CR 9       // gouraud: interpolated vertex colour
#define GP_CG 10
#define GP_CB 11
#define GP_KR 12      // split path, frames with vertex colours: the kd multiplier (colour, or 1);
                      // a relit G-buffer with albedo: kd itself (FrameParams.kd_replace)
#define GP_KG 13
#define GP_KB 14
#define GP_COUNT 12   // planes of every frame; GP_KR..GP_KB follow when FrameParams.any_color
#define GP_U 15       // the uv output (WANT_UV): the mesh's uv at the pixel centre, 0 where empty or none
#define GP_V 16

// Output colour planes (per band): R, G, B, A, albedo R, G, B.
#define OP_R 0
#define OP_A 3
#define OP_ALBEDO 4
#define OP_COUNT 7

// Counter slots.
#define CT_CLIP 0         // triangles appended to the clip list
#define CT_CLIP_VERTS 1   // vertices appended by the clip kernel
#define CT_CLIP_RECS 2    // records appended by the clip kernel
#define CT_BIN_TOTAL 3    // bin entries (sum of tile counts)
#define CT_COUNT 8

// Texture sampler values (render/image/texture.h WrapMode, TextureFilter: the enum order).
#define TEX_REPEAT 0u
#define TEX_CLAMP 1u
#define TEX_MIRRORED 2u
#define TEX_NEAREST 0u
#define TEX_BILINEAR 1u
#define TEX_TRILINEAR 2u
#define TEX_MAX_LEVELS 16

// Output request bits (FrameParams.want).
#define WANT_RGBA 1u
#define WANT_ALBEDO 2u
#define WANT_Z 4u
#define WANT_N 8u
#define WANT_P 16u
#define WANT_ID 32u
#define WANT_HALF 64u   // output colour planes (rgba, albedo) as binary16, round to nearest even
#define WANT_UV 128u

// ---- Buffer structs: 4-byte fields only, no float3 ----
typedef struct {
  int width, height;          // image size
  int padded_width;           // tiles_x * TILE
  int band_rows;              // rows of the current band's planes (multiple of TILE)
  int tiles_x, tiles_y;       // tiles of the whole image
  int shading;                // SHADE_*
  uint light_count;
  float eye[4];               // camera position (w unused)
  float ambient[4];
  float background[4];
  uint want;                  // WANT_* bits
  uint plane_stride;          // elements per band plane: tiles_x * band tile rows * TILE * TILE
  uint vertex_capacity;       // vertex records allocated (vertex_count + clip vertices + slack)
  uint record_capacity;       // triangle records allocated (triangle_count + clip records)
  uint triangle_count;        // records [0, triangle_count) are the unclipped triangles
  uint vertex_count;          // transformed vertices of all objects (clip vertices follow)
  uint clip_vertex_capacity;  // room for appended vertices
  uint clip_record_capacity;  // room for appended records
  uint bin_capacity;          // room for bin entries
  uint resolve_mode;          // 0: by winner count, 1: always by record, 2: always by pixel (tests)
  uint any_color;             // some object's mesh has vertex colours or a texture (kd multipliers GP_KR..GP_KB)
  uint samples;               // colour samples per pixel (outputs.samples: 1, 4, 9, 16)
  int sample_x, sample_y;     // the pass's sample offset in 1/256 pixel: 128, 128 (the pixel centre)
  int sample_lo, sample_hi;   // smallest and largest offset of the frame's pattern (boxes, binning)
  uint accumulate;            // reserved, 0 (session 7's per-sample passes added to accumulators)
  uint kd_replace;            // shade_gbuffer: GP_KR..GP_KB replace kd instead of scaling it (a relit G-buffer's albedo)
  uint any_texture;           // some object samples a texture (vuv records, TextureParams, texels)
  uint any_uv;                // the vuv records are written: a texture is sampled or the uv output asked
  uint any_table;             // some object has a material table of several entries (tri_materials)
} FrameParams;

typedef struct {
  float clip[16];             // clip_from_model, column-major m[c*4+r]
  float eye[16];              // eye_from_model
  float world[16];            // world_from_model
  float normal[12];           // normal_from_model 3x3 column-major (9 used)
  uint mesh_vertex_base;      // first vertex of the mesh in the uploaded positions/normals
  uint mesh_index_base;       // first index of the mesh in the uploaded indices
  uint vertex_base;           // first transformed vertex of this object
  uint vertex_count;
  uint triangle_count;
  uint first_triangle;        // global index of triangle 0 (record slot, tie-break order)
  uint material;
  uint double_sided;
  uint has_color;             // the mesh has vertex colours (vtint records of its vertices)
  uint mesh_color_base;       // first vertex of the mesh in the uploaded colours (has_color only)
  uint has_uv;                // the mesh has texture coordinates (vuv records of its vertices)
  uint mesh_uv_base;          // first vertex of the mesh in the uploaded uvs (has_uv only)
  uint material_count;        // entries of the object's material table, materials[material ..], >= 1
  uint mesh_material_base;    // first triangle of the mesh in tri_materials (material_count > 1 only)
} ObjectParams;

typedef struct {
  float ka[4], kd[4], ks[4], emission[4];
  float shininess;
  uint double_sided;
  int texture;                // index into the TextureParams table, -1: no kd_texture
  uint pad1;
} MaterialParams;

// One textured material's texture (recipe 11): its UV transform and where its levels sit in the
// frame's texel buffer (16-bit linear R, G, B, t / 65535; alpha is not stored). Level l is
// max(1, width >> l) x max(1, height >> l) texels, rows top to bottom, each row padded by its wrap_s
// neighbours: texel x of row y is i = level_offset[l] + y * (w_l + 2) + x + 1, its R and G at ushorts
// 2i and 2i + 1 (one plane, interleaved), its B at 2 * plane + i (cl_pack::pad_texture_rows).
typedef struct {
  float transform[8];         // u' = (t0 u + t1 v) + t2, v' = (t3 u + t4 v) + t5; 6, 7 unused
  uint width, height;         // level 0
  uint levels;                // 1 without mips
  uint wrap_s, wrap_t;        // TEX_REPEAT, TEX_CLAMP, TEX_MIRRORED
  uint filter;                // TEX_NEAREST, TEX_BILINEAR, TEX_TRILINEAR
  uint plane;                 // texels of all the frame's textures: the B plane starts at ushort 2 * plane
  uint pad1;
  uint level_offset[TEX_MAX_LEVELS];  // first texel of level l in the texel buffer
} TextureParams;

typedef struct {
  int type;                   // LIGHT_*
  int samples;                // area: k
  float exponent;             // spot
  float cos_cutoff;           // spot
  float position[4];
  float direction[4];         // unit
  float radiance[4];          // colour * intensity (area: whole light)
  float attenuation[4];       // a0, a1, a2
  float u[4], v[4];           // area edge vectors
  float emit_normal[4];       // area: normalize(u x v)
} LightParams;

// SW-wide vector types of the explicit-vector kernels (lighting, transform, vertex shading).
#if SW == 16
typedef float16 vfloat;
typedef int16 vint;
typedef uint16 vuint;
#define VLOAD(o, p) vload16(o, p)
#define VSTORE(v, o, p) vstore16(v, o, p)
#define as_vint as_int16
#define as_vuint as_uint16
#define as_vfloat as_float16
#define convert_vint convert_int16
#define convert_vfloat convert_float16
#define vany mask_any16
#else
#error "SW must be 16 (== TILE)"
#endif

// ---- Helpers ----
// Hot helpers are forced inline: PoCL otherwise passes vector structs by value through memory.
#define INLINE inline __attribute__((always_inline))

// Recipe 10: o_k(a), the offset of sample column (row) a of the k x k grid in 1/256 pixel, row k - 1
// (render/recipe.h kSampleOffsets; the layout probe compares them).
constant int SAMPLE_OFFSETS[MAX_SAMPLE_GRID][MAX_SAMPLE_GRID] = {
    {128, 0, 0, 0}, {64, 192, 0, 0}, {43, 128, 213, 0}, {32, 96, 160, 224}};

// Writes SW values of output colour plane `plane` (OP_*) at element `at` of the band: as float, or,
// when the frame asks for half outputs, as binary16 rounded to nearest even (vstore_half needs no
// cl_khr_fp16; PoCL's is exact for every float and vectorized with the conversion instruction).
// Output planes hold plane_stride elements of whichever type.
INLINE void store_output(const global FrameParams* fp, global float* oplanes, int plane, uint at, vfloat v) {
  const uint off = (uint)plane * fp->plane_stride + at;
  if (fp->want & WANT_HALF)
    vstore_half16_rte(v, 0, (global half*)oplanes + off);
  else
    VSTORE(v, 0, oplanes + off);
}

// any() of a comparison mask (lanes 0 or -1). PoCL's any() is a chain of shuffles and branches; an
// OR tree over ulong lanes is ~10 shuffles and ORs; Clang's reduction of the sign-bit compare is one
// mask test (kortest on AVX-512).
// Other compilers get the OR tree.
#if defined(__has_builtin)
#if __has_builtin(__builtin_reduce_or)
#define CLSHADE_REDUCE_OR 1
#endif
#endif
#ifdef CLSHADE_REDUCE_OR
INLINE int mask_any8(int8 m) { return __builtin_reduce_or(m < 0) != 0; }
INLINE int mask_any16(int16 m) { return __builtin_reduce_or(m < 0) != 0; }
#else
INLINE int mask_any8(int8 m) {
  ulong4 u = as_ulong4(m);
  return ((u.s0 | u.s1) | (u.s2 | u.s3)) != 0ul;
}
INLINE int mask_any16(int16 m) {
  ulong8 u = as_ulong8(m);
  return (((u.s0 | u.s1) | (u.s2 | u.s3)) | ((u.s4 | u.s5) | (u.s6 | u.s7))) != 0ul;
}
#endif

// The material of a drawn record of object `obj` with key `key` (setup.cl: (triangle << 3) | fan):
// the object's own, or, for an object with a table (ObjectParams.material_count > 1), the entry its
// mesh gives the record's triangle in tri_materials (the host validated it; a bad entry gets the
// table's first). CPU twin: render/ref/raster.cpp setup_triangle's Triangle::material.
INLINE uint record_material(const global ObjectParams* objects, const global uint* tri_materials, uint obj, uint key) {
  const global ObjectParams* o = objects + obj;
  if (o->material_count <= 1u) return o->material;
  const uint i = (key >> 3) - o->first_triangle;  // the triangle's index in its mesh
  const uint entry = i < o->triangle_count ? tri_materials[o->mesh_material_base + i] : 0u;
  return o->material + (entry < o->material_count ? entry : 0u);
}

// First element of tile (tx, ty) in a band plane (tile-major layout).
INLINE uint band_tile_base(const global FrameParams* fp, int band_ty0, int tx, int ty) {
  return (uint)(((ty - band_ty0) * fp->tiles_x + tx) * TILE * TILE);
}

// Pixel range [lo, hi] with a sample (256*i + o, o in [olo, ohi]: the frame's pattern; the pixel
// centre o = 128 without anti-aliasing) within [a, b] (1/256 pixel units), clamped to [0, n-1].
// Empty when lo > hi.
INLINE int2 sample_range(int a, int b, int n, int olo, int ohi) {
  int lo = (a - ohi + 255) >> 8;   // ceil((a - ohi) / 256), arithmetic shift = floor division
  int hi = (b - olo) >> 8;         // floor((b - olo) / 256)
  return (int2)(max(lo, 0), min(hi, n - 1));
}

// Is the directed edge a -> b top-left (recipe section 6)?
INLINE int is_top_left(int ax, int ay, int bx, int by) {
  int dx = bx - ax, dy = by - ay;
  return (dy == 0 && dx > 0) || dy < 0;
}

// Window position of one clip-space vertex (recipe section 4), for the clip kernel (transform.cl
// has the same steps on vectors).
// Returns the VF_WINDOW bit when the vertex may be rasterized (w > 0, everything finite).
INLINE uint project_vertex(const global FrameParams* fp, float qx, float qy, float qz, float qw,
                           int* X, int* Y, float* zn, float* rw) {
  float xn = qx / qw;
  float yn = qy / qw;
  *zn = qz / qw;
  *rw = 1.0f / qw;
  float xw = (xn + 1.0f) * (0.5f * (float)fp->width);
  float yw = (1.0f - yn) * (0.5f * (float)fp->height);
  float sx = xw * 256.0f, sy = yw * 256.0f;
  // Inside the guard band |xn|, |yn| <= ~128, so sx, sy stay far below 2^31; anything else is masked.
  int ok = qw > 0.0f && isfinite(sx) && isfinite(sy) && fabs(sx) < 2.0e9f && fabs(sy) < 2.0e9f;
  *X = convert_int(rint(ok ? sx : 0.0f));  // round half to even, exact
  *Y = convert_int(rint(ok ? sy : 0.0f));
  return ok ? VF_WINDOW : 0u;
}


// Candidate pixel box of a triangle with vertex records a, b, c: x in [s.x, s.y], y in [s.z, s.w]
// (empty when s.x > s.y or s.z > s.w). Stored in the record (record_box) by the triangle stage.
INLINE int4 triangle_pixel_box(const global FrameParams* fp, const global uint4* vraster, uint a, uint b, uint c) {
  int4 va = as_int4(vraster[a]), vb = as_int4(vraster[b]), vc = as_int4(vraster[c]);
  int2 xr = sample_range(min(min(va.x, vb.x), vc.x), max(max(va.x, vb.x), vc.x), fp->width, fp->sample_lo,
                         fp->sample_hi);
  int2 yr = sample_range(min(min(va.y, vb.y), vc.y), max(max(va.y, vb.y), vc.y), fp->height, fp->sample_lo,
                         fp->sample_hi);
  return (int4)(xr.x, xr.y, yr.x, yr.y);
}

// The box stored in a record, as triangle_pixel_box returned it (x0, x1, y0, y1).
INLINE int4 record_box(uint8 rec) {
  return (int4)((int)(rec.s6 & 0xFFFFu), (int)(rec.s6 >> 16), (int)(rec.s7 & 0xFFFFu), (int)(rec.s7 >> 16));
}

// Packs a non-empty box for a record.
INLINE uint2 pack_box(int4 box) {
  return (uint2)((uint)box.x | ((uint)box.y << 16), (uint)box.z | ((uint)box.w << 16));
}

// Edge value E = (b.x-a.x)*(S.y-a.y) - (b.y-a.y)*(S.x-a.x) maximized over the samples (offsets
// olo..ohi) of pixels [i0, i1] x [j0, j1] (E is linear: the maximum is at the corner its gradient
// points to).
INLINE long edge_max(int4 a, int4 b, int i0, int i1, int j0, int j1, int olo, int ohi) {
  const long dx = (long)b.x - a.x, dy = (long)b.y - a.y;
  const long sx = dy < 0 ? (long)i1 * SUBPIXEL + ohi : (long)i0 * SUBPIXEL + olo;
  const long sy = dx > 0 ? (long)j1 * SUBPIXEL + ohi : (long)j0 * SUBPIXEL + olo;
  return dx * (sy - a.y) - dy * (sx - a.x);
}

// Can the rasterized triangle (v0, v1, v2; area2 > 0) cover a pixel of tile (tx, ty) within its box?
// False only when some edge is negative at every sample of the tile: then no sample is covered
// (recipe section 6), so binning may skip the tile. Exact, just conservative at E == 0.
INLINE int tile_overlaps(const global FrameParams* fp, int4 v0, int4 v1, int4 v2, int4 box, int tx, int ty) {
  const int i0 = max(box.x, tx * TILE), i1 = min(box.y, tx * TILE + TILE - 1);
  const int j0 = max(box.z, ty * TILE), j1 = min(box.w, ty * TILE + TILE - 1);
  const int lo = fp->sample_lo, hi = fp->sample_hi;
  return edge_max(v1, v2, i0, i1, j0, j1, lo, hi) >= 0 && edge_max(v2, v0, i0, i1, j0, j1, lo, hi) >= 0 &&
         edge_max(v0, v1, i0, i1, j0, j1, lo, hi) >= 0;
}

// Counts a live record into the tiles of its (non-empty) box that its triangle may cover (the same
// tiles bin_fill lists). Atomics: tile_counts.
INLINE void count_tiles(const global FrameParams* fp, int4 v0, int4 v1, int4 v2, int4 box, global uint* tile_counts) {
  const int tx0 = box.x / TILE, tx1 = box.y / TILE, ty0 = box.z / TILE, ty1 = box.w / TILE;
  const int single = tx0 == tx1 && ty0 == ty1;
  for (int ty = ty0; ty <= ty1; ++ty)
    for (int tx = tx0; tx <= tx1; ++tx)
      if (single || tile_overlaps(fp, v0, v1, v2, box, tx, ty)) atomic_inc(&tile_counts[ty * fp->tiles_x + tx]);
}
