// Relighting (render/relight.h): request checks against the G-buffer, setups per rig, one
// shade_gbuffer call on the backend.
#include "render/relight.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "render/error.h"

namespace clshade {

GBufferFacts gbuffer_facts(const GBuffer& g) {
  GBufferFacts f;
  f.width = g.width;
  f.height = g.height;
  f.has_albedo = !g.albedo.empty();
  f.has_z = !g.z.empty();
  f.ids = gbuffer_ids(g);
  return f;
}

std::vector<FrameSetup> relight_setups(const RelightRequest& request, const GBufferFacts& facts) {
  std::vector<FrameSetup> setups;
  for (std::size_t r = 0; r < request.rigs.size(); ++r) {
    const RelightRig& rig = request.rigs[r];
    if (rig.scene.width != facts.width || rig.scene.height != facts.height)
      throw std::invalid_argument("relight: the request is not sized for this G-buffer");
    const Outputs& outputs = rig.scene.outputs;
    for (std::size_t i = 0; i < outputs.channels.size(); ++i) {
      const OutputChannel c = outputs.channels[i];
      if ((c == OutputChannel::z && !facts.has_z) || c == OutputChannel::uv)  // uploaded G-buffers carry no uv
        throw RequestError("/outputs/channels/" + std::to_string(i), "the G-buffer has no such channel");
    }
    if (facts.ids.covered && !rig.object_materials.empty() && facts.ids.max_id >= rig.object_materials.size()) {
      throw RequestError(rig.object_materials_path,
                         "the G-buffer has object id " + std::to_string(facts.ids.max_id) + " but only " +
                             std::to_string(rig.object_materials.size()) + " entries are given");
    }
    setups.push_back(prepare_relight(rig.scene, rig.object_materials));
  }
  return setups;
}

std::vector<Frame> relight(Renderer& renderer, const RelightRequest& request, const GBuffer& g,
                           const GBufferFacts& facts, PhaseTimes* times) {
  std::vector<Frame> frames(request.rigs.size());
  relight_each(renderer, request, g, facts, [&](std::size_t i, Frame&& f) { frames.at(i) = std::move(f); }, times);
  return frames;
}

void relight_each(Renderer& renderer, const RelightRequest& request, const GBuffer& g, const GBufferFacts& facts,
                  const FrameSink& sink, PhaseTimes* times) {
  const std::vector<FrameSetup> setups = relight_setups(request, facts);
  renderer.shade_gbuffer_each(
      g, setups, request.rigs.at(0).scene.outputs,
      [&](std::size_t i, Frame&& f) {
        f.attributes["rig"] = request.rigs.at(i).name;
        f.attributes["relight"] = "true";
        sink(i, std::move(f));
      },
      times, &facts.ids);  // facts scanned the ids: the backend does not again
}

BatchExrResult relight_batch_exr(Renderer& renderer, const RelightRequest& request, const GBuffer& g,
                                 const GBufferFacts& facts, const BatchExrOptions& options, PhaseTimes* times) {
  return produce_batch_exr(
      renderer, [&](const FrameSink& sink) { relight_each(renderer, request, g, facts, sink, times); },
      request.rigs.size(), request.rigs.at(0).scene.outputs, request.batch, options);
}

BatchExrResult relight_frames_exr(Renderer& renderer, const RelightRequest& request, const GBuffer& g,
                                  const GBufferFacts& facts, const FrameFileSink& sink,
                                  const BatchExrOptions& options, PhaseTimes* times) {
  return produce_frames_exr(
      renderer, [&](const FrameSink& frames) { relight_each(renderer, request, g, facts, frames, times); },
      request.rigs.size(), request.rigs.at(0).scene.outputs, sink, options);
}

}  // namespace clshade
