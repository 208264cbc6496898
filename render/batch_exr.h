// A batch rendered and encoded as a pipeline: the renderer's thread renders frame i + 1 while an
// encoder thread compresses frame i into an ExrBatchWriter, and each encoded frame goes back to the
// renderer (Renderer::recycle) for a later frame to render into. The CLI's render command and the
// worker's render operation use it; the file's bytes are those encode_exr makes of the same frames.
// render_frames_exr is the same pipeline with one single-part file per frame (a job's frames).
#pragma once
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "render/image/exr.h"
#include "render/renderer.h"

namespace clshade {

// Frames rendered and not yet encoded (waiting, or being encoded) beside the one being rendered:
// the renderer waits for the encoder rather than hold more.
constexpr std::size_t kMaxFramesInFlight = 2;

struct BatchExrOptions {
  ExrEncodeOptions encode;
  // Plane capacity the renderer may keep of the frames handed back (0: kMaxFramesInFlight + 1
  // frames' worth, what the pipeline circulates).
  std::size_t recycle_bytes = 0;
  bool pipelined = true;  // false: render every frame, then encode them (the old order; bench/ and tests)
  // Non-empty: the file goes there, `bytes` stays empty; ZIP/ZIPS chunks are written as each frame is
  // encoded (ExrBatchWriter::write_as_added), the rest at the end; a failed batch leaves no file.
  std::string path;
  // The file in BatchExrResult::text instead of `bytes` (a service's reply payload: no copy).
  bool as_text = false;
};

struct BatchExrResult {
  std::vector<std::uint8_t> bytes;  // the EXR file (empty when options.path was given, or as_text)
  std::string text;                 // the EXR file when options.as_text
  std::size_t frames = 0;
  double render_ms = 0;   // wall time of Renderer::render_each (waits for the encoder included)
  double encode_ms = 0;   // the encoder's busy time: every frame's add() plus finish()
  double tail_ms = 0;     // from the last frame rendered until the file was done (what overlap did not hide)
  double assemble_ms = 0; // ExrBatchWriter::finish: headers, offset tables and the chunks not yet in the file
  double early_write_ms = 0;  // chunks written into options.path as frames were encoded (inside encode_ms)
  std::size_t parts_written_early = 0;  // parts whose chunks went into the file that way (ExrBatchWriter)
  std::size_t max_in_flight = 0;  // the most frames that were waiting or encoding at once
};

// Renders every camera of `scene` (meshes resolved) with `renderer` and encodes the frames into one
// EXR (multi-part when scene.batch), per scene.outputs. ZIP/ZIPS: memory holds at most
// kMaxFramesInFlight + 1 frames plus the compressed chunks; other compressions keep every frame
// until the end (OpenEXR's writer takes them at once). Errors of either side are rethrown once both
// have stopped.
BatchExrResult render_batch_exr(Renderer& renderer, const Scene& scene, const BatchExrOptions& options = {},
                                PhaseTimes* times = nullptr);

// Hands frames 0 .. frame_count - 1 to a sink in order (a Renderer::render_each or
// shade_gbuffer_each call bound to its arguments): what the pipeline below encodes.
using FrameProducer = std::function<void(const FrameSink& sink)>;

// render_batch_exr over any producer of `frame_count` frames of `outputs` (relighting's rigs:
// render/relight.h relight_batch_exr); encoded frames go back to `renderer` (Renderer::recycle).
BatchExrResult produce_batch_exr(Renderer& renderer, const FrameProducer& produce, std::size_t frame_count,
                                 const Outputs& outputs, bool multipart, const BatchExrOptions& options = {});

// Takes frame `camera`'s single-part EXR on the encoder thread, as soon as it is encoded (a job's
// runner stores it there). May throw to stop the render (rethrown by render_frames_exr).
using FrameFileSink = std::function<void(std::size_t camera, const std::vector<std::uint8_t>& exr)>;

// Renders every camera of `scene` like render_batch_exr, but encodes each frame into its own
// single-part EXR (encode_exr of that one frame, scene.batch ignored) and hands it to `sink` in
// camera order while the next frame renders. `options.path` is not used; `bytes` stays empty and
// assemble_ms 0.
BatchExrResult render_frames_exr(Renderer& renderer, const Scene& scene, const FrameFileSink& sink,
                                 const BatchExrOptions& options = {}, PhaseTimes* times = nullptr);

// render_frames_exr over any producer (a relight job's rigs).
BatchExrResult produce_frames_exr(Renderer& renderer, const FrameProducer& produce, std::size_t frame_count,
                                  const Outputs& outputs, const FrameFileSink& sink, const BatchExrOptions& options = {});

}  // namespace clshade
