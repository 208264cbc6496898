// Vertex stage: model -> clip / world / eye, clip-plane outcodes, projection to the window and the
// fixed-point snap (docs/recipe.md sections 2-4). CPU twin: the vertex loop of render/ref_renderer.cpp.
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per vertex of object `obj`, local size kLocalVertex; global size rounded
// up, extra items return. Args: frame params, object table, object index, model positions and
// normals (xyz interleaved, whole upload), vertex planes (VP_*).
// FP: FP_CONTRACT OFF; sums left to right as in recipe section 2.
kernel void transform_vertices(const global FrameParams* fp, const global ObjectParams* objects, uint obj,
                               const global float* positions, const global float* normals,
                               global float* vplanes) {
  const global ObjectParams* o = objects + obj;
  uint i = get_global_id(0);
  if (i >= o->vertex_count) return;
  uint src = o->mesh_vertex_base + i;
  uint dst = o->vertex_base + i;
  uint vs = fp->vertex_stride;
  global uint* vplanes_u = (global uint*)vplanes;
  global int* vplanes_i = (global int*)vplanes;

  float x = positions[3 * src + 0], y = positions[3 * src + 1], z = positions[3 * src + 2];
  float qx = mat_row(o->clip, 0, x, y, z);
  float qy = mat_row(o->clip, 1, x, y, z);
  float qz = mat_row(o->clip, 2, x, y, z);
  float qw = mat_row(o->clip, 3, x, y, z);
  float px = mat_row(o->world, 0, x, y, z);
  float py = mat_row(o->world, 1, x, y, z);
  float pz = mat_row(o->world, 2, x, y, z);
  float ze = -mat_row(o->eye, 2, x, y, z);
  float nx0 = normals[3 * src + 0], ny0 = normals[3 * src + 1], nz0 = normals[3 * src + 2];
  const global float* nm = o->normal;
  float nx = (nm[0] * nx0 + nm[3] * ny0) + nm[6] * nz0;
  float ny = (nm[1] * nx0 + nm[4] * ny0) + nm[7] * nz0;
  float nz = (nm[2] * nx0 + nm[5] * ny0) + nm[8] * nz0;

  uint flags = clip_outcode(qx, qy, qz, qw);
  int finite = isfinite(qx) && isfinite(qy) && isfinite(qz) && isfinite(qw);
  flags |= finite ? 0u : VF_NONFINITE;
  int X = 0, Y = 0;
  float zn = 0.0f, rw = 0.0f;
  uint win = project_vertex(fp, qx, qy, qz, qw, &X, &Y, &zn, &rw);
  flags |= (flags == 0u) ? win : 0u;

  vplanes[VP_QX * vs + dst] = qx;
  vplanes[VP_QY * vs + dst] = qy;
  vplanes[VP_QZ * vs + dst] = qz;
  vplanes[VP_QW * vs + dst] = qw;
  vplanes_i[VP_X * vs + dst] = X;
  vplanes_i[VP_Y * vs + dst] = Y;
  vplanes[VP_ZN * vs + dst] = zn;
  vplanes[VP_RW * vs + dst] = rw;
  vplanes[VP_PX * vs + dst] = px;
  vplanes[VP_PY * vs + dst] = py;
  vplanes[VP_PZ * vs + dst] = pz;
  vplanes[VP_ZE * vs + dst] = ze;
  vplanes[VP_NX * vs + dst] = nx;
  vplanes[VP_NY * vs + dst] = ny;
  vplanes[VP_NZ * vs + dst] = nz;
  vplanes_u[VP_FLAGS * vs + dst] = flags;
}
