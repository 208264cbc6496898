// Start-up probe: the device's sizes and offsets of the buffer structs, compared with
// render/cl/layouts.h (kLayoutProbe) before the first frame.
#pragma OPENCL FP_CONTRACT OFF

#define OFFSET_OF(v, f) ((uint)((char*)&(v).f - (char*)&(v)))

// NDRange: 1D, global 1, local 1. Writes 37 uints.
kernel void layout_probe(global uint* out) {
  if (get_global_id(0) != 0) return;
  FrameParams fp;
  ObjectParams op;
  MaterialParams mp;
  LightParams lp;
  TextureParams tp;
  out[0] = sizeof(FrameParams);
  out[1] = OFFSET_OF(fp, eye);
  out[2] = OFFSET_OF(fp, want);
  out[3] = OFFSET_OF(fp, bin_capacity);
  out[4] = sizeof(ObjectParams);
  out[5] = OFFSET_OF(op, normal);
  out[6] = OFFSET_OF(op, mesh_vertex_base);
  out[7] = OFFSET_OF(op, double_sided);
  out[8] = OFFSET_OF(op, has_color);
  out[9] = OFFSET_OF(fp, any_color);
  out[10] = OFFSET_OF(fp, sample_x);
  out[11] = OFFSET_OF(fp, accumulate);
  out[12] = sizeof(MaterialParams);
  out[13] = OFFSET_OF(mp, shininess);
  out[14] = sizeof(LightParams);
  out[15] = OFFSET_OF(lp, position);
  out[16] = OFFSET_OF(lp, emit_normal);
  out[17] = sizeof(TextureParams);
  out[18] = OFFSET_OF(tp, level_offset);
  out[19] = OFFSET_OF(fp, any_table);
  out[20] = OFFSET_OF(op, material_count);
  for (int i = 0; i < MAX_SAMPLE_GRID * MAX_SAMPLE_GRID; ++i)  // constants, not layout: recipe 10's offsets
    out[21 + i] = (uint)SAMPLE_OFFSETS[i / MAX_SAMPLE_GRID][i % MAX_SAMPLE_GRID];
}
