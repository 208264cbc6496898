// Vertex stage: model -> clip / world / eye, clip-plane outcodes, projection to the window and the
// fixed-point snap (docs/recipe.md sections 2-4). CPU twin: transform_vertices in render/ref/raster.cpp.
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per SW consecutive vertices of object `obj` (explicit SW-wide vectors:
// PoCL's implicit vectorizer gave up on this kernel), local size kLocalVertex; extra items return.
// Args: frame params, object table, object index, model positions and normals (xyz interleaved,
// the whole upload), the vertex records vraster / vattr / vclip (common.cl); for an object whose mesh
// has vertex colours, its colours (r,g,b interleaved) are copied to the vtint records; in a frame with
// textures or the uv output (any_uv), a mesh's uvs (u,v interleaved) to the vuv records, (0, 0) for
// a mesh without.
// FP: FP_CONTRACT OFF; row r of A p is ((A[0][r]*x + A[1][r]*y) + A[2][r]*z) + A[3][r].
kernel void transform_vertices(const global FrameParams* fp, const global ObjectParams* objects, uint obj,
                               const global float* positions, const global float* normals,
                               global uint4* vraster, global float* vattr, global float4* vclip,
                               const global float* colors, global float4* vtint, const global float* uvs,
                               global float2* vuv) {
  const global ObjectParams* o = objects + obj;
  const uint n = o->vertex_count, base = get_global_id(0) * SW;
  if (base >= n) return;
  const uint count = min((uint)SW, n - base);
  const uint src0 = o->mesh_vertex_base + base, dst0 = o->vertex_base + base;

  // Gather the interleaved model data into lanes (lanes past the end repeat the last vertex).
  float ax[SW], ay[SW], az[SW], bx[SW], by[SW], bz[SW];
  for (uint l = 0; l < SW; ++l) {
    const uint s = src0 + min(l, count - 1u);
    ax[l] = positions[3 * s + 0];
    ay[l] = positions[3 * s + 1];
    az[l] = positions[3 * s + 2];
    bx[l] = normals[3 * s + 0];
    by[l] = normals[3 * s + 1];
    bz[l] = normals[3 * s + 2];
  }
  const vfloat x = VLOAD(0, ax), y = VLOAD(0, ay), z = VLOAD(0, az);
  const vfloat nx0 = VLOAD(0, bx), ny0 = VLOAD(0, by), nz0 = VLOAD(0, bz);

  const global float* C = o->clip;
  const global float* M = o->world;
  const global float* E = o->eye;
  const global float* Nm = o->normal;
  const vfloat qx = ((C[0] * x + C[4] * y) + C[8] * z) + C[12];
  const vfloat qy = ((C[1] * x + C[5] * y) + C[9] * z) + C[13];
  const vfloat qz = ((C[2] * x + C[6] * y) + C[10] * z) + C[14];
  const vfloat qw = ((C[3] * x + C[7] * y) + C[11] * z) + C[15];
  const vfloat px = ((M[0] * x + M[4] * y) + M[8] * z) + M[12];
  const vfloat py = ((M[1] * x + M[5] * y) + M[9] * z) + M[13];
  const vfloat pz = ((M[2] * x + M[6] * y) + M[10] * z) + M[14];
  const vfloat ze = -(((E[2] * x + E[6] * y) + E[10] * z) + E[14]);   // -(E p)[row 2]
  const vfloat nx = (Nm[0] * nx0 + Nm[3] * ny0) + Nm[6] * nz0;
  const vfloat ny = (Nm[1] * nx0 + Nm[4] * ny0) + Nm[7] * nz0;
  const vfloat nz = (Nm[2] * nx0 + Nm[5] * ny0) + Nm[8] * nz0;

  // Outcodes: bit k where d_k < 0 (planes in recipe order), VF_NONFINITE, then the window position
  // for vertices inside every plane with w > 0 (recipe section 4).
  const vfloat gw = GUARD_BAND * qw;
  vuint flags = select((vuint)(0u), (vuint)(1u), qz + qw < 0.0f);
  flags |= select((vuint)(0u), (vuint)(2u), qw - qz < 0.0f);
  flags |= select((vuint)(0u), (vuint)(4u), qx + gw < 0.0f);
  flags |= select((vuint)(0u), (vuint)(8u), gw - qx < 0.0f);
  flags |= select((vuint)(0u), (vuint)(16u), qy + gw < 0.0f);
  flags |= select((vuint)(0u), (vuint)(32u), gw - qy < 0.0f);
  const vint finite = isfinite(qx) & isfinite(qy) & isfinite(qz) & isfinite(qw);
  flags |= select((vuint)(VF_NONFINITE), (vuint)(0u), finite);
  const vfloat xn = qx / qw, yn = qy / qw, zn = qz / qw, rw = 1.0f / qw;
  const vfloat sx = ((xn + 1.0f) * (0.5f * (float)fp->width)) * 256.0f;
  const vfloat sy = ((1.0f - yn) * (0.5f * (float)fp->height)) * 256.0f;
  // Inside the guard band |xn|, |yn| <= ~128, so sx, sy stay far below 2^31.
  const vint ok = (flags == 0u) & (qw > 0.0f) & (fabs(sx) < 2.0e9f) & (fabs(sy) < 2.0e9f);
  flags |= select((vuint)(0u), (vuint)(VF_WINDOW), ok);
  const vint X = convert_vint(rint(select((vfloat)(0.0f), sx, ok)));   // round half to even, exact
  const vint Y = convert_vint(rint(select((vfloat)(0.0f), sy, ok)));

  // Scatter to the AoS records, lane by lane.
  int oX[SW], oY[SW];
  uint oF[SW];
  float o_zn[SW], o_rw[SW], o_ze[SW], opx[SW], opy[SW], opz[SW], onx[SW], ony[SW], onz[SW];
  float oqx[SW], oqy[SW], oqz[SW], oqw[SW];
  VSTORE(X, 0, oX);
  VSTORE(Y, 0, oY);
  VSTORE(flags, 0, oF);
  VSTORE(zn, 0, o_zn);
  VSTORE(rw, 0, o_rw);
  VSTORE(ze, 0, o_ze);
  VSTORE(px, 0, opx);
  VSTORE(py, 0, opy);
  VSTORE(pz, 0, opz);
  VSTORE(nx, 0, onx);
  VSTORE(ny, 0, ony);
  VSTORE(nz, 0, onz);
  VSTORE(qx, 0, oqx);
  VSTORE(qy, 0, oqy);
  VSTORE(qz, 0, oqz);
  VSTORE(qw, 0, oqw);
  for (uint l = 0; l < count; ++l) {
    const uint d = dst0 + l;
    vraster[d] = (uint4)(as_uint(oX[l]), as_uint(oY[l]), as_uint(o_zn[l]), oF[l]);
    vstore8((float8)(o_rw[l], o_ze[l], opx[l], opy[l], opz[l], onx[l], ony[l], onz[l]), d, vattr);
    vclip[d] = (float4)(oqx[l], oqy[l], oqz[l], oqw[l]);
  }
  if (o->has_color) {
    const uint c0 = o->mesh_color_base + base;
    for (uint l = 0; l < count; ++l)
      vtint[dst0 + l] = (float4)(colors[3 * (c0 + l)], colors[3 * (c0 + l) + 1], colors[3 * (c0 + l) + 2], 0.0f);
  }
  if (fp->any_uv && o->has_uv) {
    const uint u0 = o->mesh_uv_base + base;
    for (uint l = 0; l < count; ++l) vuv[dst0 + l] = (float2)(uvs[2 * (u0 + l)], uvs[2 * (u0 + l) + 1]);
  } else if (fp->any_uv) {  // a mesh without uvs: (0, 0), as the reference's ClipVertex
    for (uint l = 0; l < count; ++l) vuv[dst0 + l] = (float2)(0.0f);
  }
}
