// Shared layouts, constants and small helpers of every clshade kernel (prepended to each program).
// Host mirrors: render/cl_layouts.h (static_asserts on sizes and offsets). Numeric rules: docs/recipe.md.
#pragma OPENCL FP_CONTRACT OFF

// ---- Constants (mirrored in render/cl_layouts.h) ----
#define TILE 16                 // screen tile side in pixels (binning and raster unit)
#define CW 8                    // chunk width: pixels per vector operation in the tile kernels
#define SW 16                   // shading width: pixels (or vertices) per vector in lighting.cl (== TILE)
#define SUBPIXEL 256            // 1 << kSubpixelBits
#define GUARD_BAND 128.0f       // kGuardBand
#define KEY_EMPTY 0xFFFFFFFFu   // vis key of an uncovered pixel
#define KEY_DEAD 0xFFFFFFFFu    // record key of a dropped triangle
#define KEY_CLIP 0xFFFFFFFEu    // record key of a triangle that needs clipping (clip kernel redoes it)
#define ID_EMPTY 0xFFFFFFFFu    // object id of an uncovered pixel
#define BACK_FACE 0x80000000u   // bit in a record's info word: drawn back face

// Shading modes (ShadingMode) and light types (LightType), same order as render/scene.h.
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

// Vertex planes (one buffer, plane p at p * vertex_stride; int planes stored bit-cast).
#define VP_QX 0
#define VP_QY 1
#define VP_QZ 2
#define VP_QW 3
#define VP_X 4        // int: window x in 1/256 pixel
#define VP_Y 5        // int: window y in 1/256 pixel
#define VP_ZN 6       // NDC z
#define VP_RW 7       // 1 / q.w
#define VP_PX 8       // world position
#define VP_PY 9
#define VP_PZ 10
#define VP_ZE 11      // eye depth
#define VP_NX 12      // world normal (not normalized)
#define VP_NY 13
#define VP_NZ 14
#define VP_FLAGS 15   // uint: VF_* bits
#define VP_CFR 16     // gouraud front colour
#define VP_CFG 17
#define VP_CFB 18
#define VP_CBR 19     // gouraud back colour
#define VP_CBG 20
#define VP_CBB 21
#define VP_COUNT 22

// Triangle record planes (one buffer, plane p at p * record_stride). Record t < triangle_count is
// triangle t unclipped; clipped fans are appended after triangle_count.
#define RP_V0 0       // vertex indices of the rasterized (area2 > 0) triangle
#define RP_V1 1
#define RP_V2 2
#define RP_KEY 3      // (triangle << 3) | fan index; KEY_DEAD / KEY_CLIP
#define RP_INFO 4     // object index | BACK_FACE
#define RP_INV_AREA 5 // float: 1.0f / (float)area2
#define RP_FNX 6      // flat normal (normalized, flipped for back faces)
#define RP_FNY 7
#define RP_FNZ 8
#define RP_COUNT 9

// G-buffer planes (one buffer per band, plane p at p * plane_stride). Tile-major: the 256 pixels of a
// tile are contiguous (row by row), tiles in band order (band_tile_base). Writing a tile's rows
// into row-major planes (16 lines 7.5 KiB apart) ran at ~4.5 GB/s here; contiguous tiles stream.
#define GP_VIS 0      // uint: winning key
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
#define GP_COUNT 12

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

// Output request bits (FrameParams.want).
#define WANT_RGBA 1u
#define WANT_ALBEDO 2u
#define WANT_Z 4u
#define WANT_N 8u
#define WANT_P 16u
#define WANT_ID 32u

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
  uint vertex_stride;         // elements between vertex planes
  uint record_stride;         // elements between record planes
  uint triangle_count;        // records [0, triangle_count) are the unclipped triangles
  uint vertex_count;          // transformed vertices of all objects (clip vertices follow)
  uint clip_vertex_capacity;  // room for appended vertices
  uint clip_record_capacity;  // room for appended records
  uint bin_capacity;          // room for bin entries
  uint pad0, pad1, pad2;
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
} ObjectParams;

typedef struct {
  float ka[4], kd[4], ks[4], emission[4];
  float shininess;
  uint double_sided;
  uint pad0, pad1;
} MaterialParams;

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

// ---- Helpers ----
// Hot helpers are forced inline: PoCL otherwise passes vector structs by value through memory.
#define INLINE inline __attribute__((always_inline))

// Row r of the float 4x4 column-major matrix m applied to (x, y, z, 1), in the recipe's order.
INLINE float mat_row(const global float* m, int r, float x, float y, float z) {
  return ((m[r] * x + m[4 + r] * y) + m[8 + r] * z) + m[12 + r];
}

// any() of a comparison mask (lanes 0 or -1) as an OR reduction: PoCL's any() is a chain of
// shuffles and branches, this is a few instructions.
INLINE int mask_any8(int8 m) {
  ulong4 u = as_ulong4(m);
  return ((u.s0 | u.s1) | (u.s2 | u.s3)) != 0ul;
}
INLINE int mask_any16(int16 m) {
  ulong8 u = as_ulong8(m);
  return (((u.s0 | u.s1) | (u.s2 | u.s3)) | ((u.s4 | u.s5) | (u.s6 | u.s7))) != 0ul;
}

// First element of tile (tx, ty) in a band plane (tile-major layout).
INLINE uint band_tile_base(const global FrameParams* fp, int band_ty0, int tx, int ty) {
  return (uint)(((ty - band_ty0) * fp->tiles_x + tx) * TILE * TILE);
}

// Pixel range [lo, hi] whose sample centres (256*i + 128) lie within [a, b] (1/256 pixel units),
// clamped to [0, n-1]. Empty when lo > hi.
INLINE int2 sample_range(int a, int b, int n) {
  int lo = (a - 128 + 255) >> 8;   // ceil((a - 128) / 256), arithmetic shift = floor division
  int hi = (b - 128) >> 8;         // floor((b - 128) / 256)
  return (int2)(max(lo, 0), min(hi, n - 1));
}

// Is the directed edge a -> b top-left (recipe section 6)?
INLINE int is_top_left(int ax, int ay, int bx, int by) {
  int dx = bx - ax, dy = by - ay;
  return (dy == 0 && dx > 0) || dy < 0;
}

// Window position of one clip-space vertex (recipe section 4), shared with the clip kernel.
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
  *X = ok ? convert_int(rint(sx)) : 0;  // round half to even, exact
  *Y = ok ? convert_int(rint(sy)) : 0;
  return ok ? VF_WINDOW : 0u;
}

// Outcode of a clip-space vertex: bit k set when d_k < 0 (planes in recipe order).
INLINE uint clip_outcode(float qx, float qy, float qz, float qw) {
  float gw = GUARD_BAND * qw;
  uint c = 0;
  c |= (qz + qw < 0.0f) ? 1u : 0u;     // near
  c |= (qw - qz < 0.0f) ? 2u : 0u;     // far
  c |= (qx + gw < 0.0f) ? 4u : 0u;     // left
  c |= (gw - qx < 0.0f) ? 8u : 0u;     // right
  c |= (qy + gw < 0.0f) ? 16u : 0u;    // bottom
  c |= (gw - qy < 0.0f) ? 32u : 0u;    // top
  return c;
}

// Candidate pixel box of record r: x in [s.x, s.y], y in [s.z, s.w] (empty when s.x > s.y or
// s.z > s.w). Vertex window positions come from the vertex planes.
INLINE int4 record_pixel_box(const global FrameParams* fp, const global int* vpi, const global uint* rplanes,
                             uint r) {
  uint vs = fp->vertex_stride, rs = fp->record_stride;
  uint a = rplanes[RP_V0 * rs + r], b = rplanes[RP_V1 * rs + r], c = rplanes[RP_V2 * rs + r];
  int x0 = vpi[VP_X * vs + a], x1 = vpi[VP_X * vs + b], x2 = vpi[VP_X * vs + c];
  int y0 = vpi[VP_Y * vs + a], y1 = vpi[VP_Y * vs + b], y2 = vpi[VP_Y * vs + c];
  int2 xr = sample_range(min(min(x0, x1), x2), max(max(x0, x1), x2), fp->width);
  int2 yr = sample_range(min(min(y0, y1), y2), max(max(y0, y1), y2), fp->height);
  return (int4)(xr.x, xr.y, yr.x, yr.y);
}
