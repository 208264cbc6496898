// Relighting, the library operation behind POST /v1/shade: a G-buffer (uploaded or rendered) and a
// parsed RelightRequest (render/scene/scene_json.h, parse_relight) in, one Frame per rig out, shaded
// by a backend's shade_gbuffer (the OpenCL kernel shade_gbuffer, or its twin ref::shade_gbuffer).
#pragma once
#include <vector>

#include "render/batch_exr.h"
#include "render/image/gbuffer.h"
#include "render/renderer.h"
#include "render/scene/frame_setup.h"
#include "render/scene/scene.h"

namespace clshade {

// The G-buffer facts a request is checked against without a pass over its pixels.
struct GBufferFacts {
  int width = 0, height = 0;
  bool has_albedo = false, has_z = false;
  GBufferIds ids;  // whether any pixel is covered, and the largest id
};
GBufferFacts gbuffer_facts(const GBuffer& g);

// One FrameSetup per rig. Throws RequestError naming the JSON path: a rig's object_materials (or
// the top level's) with fewer entries than the G-buffer's largest id + 1, an output channel the
// G-buffer lacks (/outputs/channels/i: Z without a Z plane). std::invalid_argument for a request
// of another size than the G-buffer (parse_relight sizes it from the G-buffer).
std::vector<FrameSetup> relight_setups(const RelightRequest& request, const GBufferFacts& facts);

// Shades `g` under every rig of `request` on `renderer` (the G-buffer handed to it once). Frames
// carry the rig name in attributes["rig"] (the EXR header's clshade/rig) and
// attributes["relight"] = "true".
std::vector<Frame> relight(Renderer& renderer, const RelightRequest& request, const GBuffer& g,
                           const GBufferFacts& facts, PhaseTimes* times = nullptr);

// relight() with each rig's frame handed to `sink` as soon as it is shaded (setup order), through
// Renderer::shade_gbuffer_each.
void relight_each(Renderer& renderer, const RelightRequest& request, const GBuffer& g, const GBufferFacts& facts,
                  const FrameSink& sink, PhaseTimes* times = nullptr);

// Every rig relit and encoded as a pipeline (render/batch_exr.h): rig i + 1 shades while rig i is
// compressed, the renderer and the encoder holding a few frames, not one per rig. One EXR, one part
// per rig (named by the rig) when request.batch; the bytes are those encode_exr makes of relight()'s
// frames with the same arguments.
BatchExrResult relight_batch_exr(Renderer& renderer, const RelightRequest& request, const GBuffer& g,
                                 const GBufferFacts& facts, const BatchExrOptions& options = {},
                                 PhaseTimes* times = nullptr);

// The same pipeline with one single-part EXR per rig, handed to `sink` in rig order (a relight
// job's frames).
BatchExrResult relight_frames_exr(Renderer& renderer, const RelightRequest& request, const GBuffer& g,
                                  const GBufferFacts& facts, const FrameFileSink& sink,
                                  const BatchExrOptions& options = {}, PhaseTimes* times = nullptr);

}  // namespace clshade
