// render_batch_exr (batch_exr.h): a bounded hand-over between the render thread (Renderer::render_each's
// sink) and one encoder thread, both guarded by one mutex and one condition variable.
#include "render/batch_exr.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>

#include "render/image/frame_pool.h"

namespace clshade {
namespace {

using Clock = std::chrono::steady_clock;
double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

void give_back(Renderer& r, Frame&& f, std::size_t recycle_bytes) {
  if (FramePool::capacity_bytes(f) == 0) return;  // the writer kept it
  const std::size_t keep = recycle_bytes ? recycle_bytes : (kMaxFramesInFlight + 1) * FramePool::capacity_bytes(f);
  std::vector<Frame> back;
  back.push_back(std::move(f));
  r.recycle(std::move(back), keep);
}

void finish(ExrBatchWriter& writer, const BatchExrOptions& options, BatchExrResult& out) {
  if (!options.path.empty()) writer.finish_to_file(options.path);
  else if (options.as_text) out.text = writer.finish_text();
  else out.bytes = writer.finish();
  out.early_write_ms = writer.early_write_ms();
  out.parts_written_early = writer.parts_written_early();
}

// The hand-over itself: `encode` (on the encoder thread) takes each frame and returns it, planes
// intact, when it is done with it (an empty Frame when it keeps it). Fills the timings of `out`
// but for assemble_ms and tail_ms; `encode_ms` is the encoder's busy time. Returns when the last
// frame was rendered.
Clock::time_point run_pipeline(Renderer& renderer, const FrameProducer& produce, std::size_t recycle_bytes,
                  const std::function<Frame(std::size_t, Frame&&)>& encode, BatchExrResult& out) {
  std::mutex m;
  std::condition_variable cv;
  std::deque<std::pair<std::size_t, Frame>> queue;
  std::size_t in_flight = 0;  // queued + being encoded
  bool closed = false;        // no more frames will come
  bool abandon = false;       // the render failed: drop what is queued
  std::exception_ptr failure;  // the encoder's
  double encode_ms = 0;

  std::thread encoder([&] {
    for (;;) {
      std::pair<std::size_t, Frame> item;
      {
        std::unique_lock<std::mutex> lock(m);
        cv.wait(lock, [&] { return !queue.empty() || closed; });
        if (queue.empty()) return;
        item = std::move(queue.front());
        queue.pop_front();
      }
      bool skip;
      {
        std::lock_guard<std::mutex> lock(m);
        skip = abandon || failure;
      }
      if (!skip) {
        try {
          const auto a = Clock::now();
          Frame back = encode(item.first, std::move(item.second));
          encode_ms += ms_between(a, Clock::now());
          give_back(renderer, std::move(back), recycle_bytes);
        } catch (...) {
          std::lock_guard<std::mutex> lock(m);
          failure = std::current_exception();
        }
      }
      {
        std::lock_guard<std::mutex> lock(m);
        --in_flight;
      }
      cv.notify_all();
    }
  });
  auto stop = [&](bool drop) {
    {
      std::lock_guard<std::mutex> lock(m);
      closed = true;
      abandon = abandon || drop;
    }
    cv.notify_all();
    if (encoder.joinable()) encoder.join();
  };

  const auto t0 = Clock::now();
  try {
    produce(
        [&](std::size_t camera, Frame&& frame) {
          std::unique_lock<std::mutex> lock(m);
          cv.wait(lock, [&] { return in_flight < kMaxFramesInFlight || failure; });
          if (failure) std::rethrow_exception(failure);  // stops the render; rethrown below as it is
          queue.emplace_back(camera, std::move(frame));
          ++in_flight;
          out.max_in_flight = std::max(out.max_in_flight, in_flight);
          lock.unlock();
          cv.notify_all();
        });
  } catch (...) {
    stop(true);
    if (failure) std::rethrow_exception(failure);  // the encoder's error, not its echo
    throw;
  }
  const auto t_rendered = Clock::now();
  out.render_ms = ms_between(t0, t_rendered);
  stop(false);
  if (failure) std::rethrow_exception(failure);
  out.encode_ms = encode_ms;
  return t_rendered;
}

// Every frame of `produce` at once, in order (the non-pipelined order).
std::vector<Frame> produce_all(const FrameProducer& produce, std::size_t frame_count) {
  std::vector<Frame> frames(frame_count);
  produce([&](std::size_t i, Frame&& f) { frames.at(i) = std::move(f); });
  return frames;
}

FrameProducer render_producer(Renderer& renderer, const Scene& scene, PhaseTimes* times) {
  return [&renderer, &scene, times](const FrameSink& sink) { renderer.render_each(scene, sink, times); };
}

}  // namespace

BatchExrResult produce_batch_exr(Renderer& renderer, const FrameProducer& produce, std::size_t frame_count,
                                 const Outputs& outputs, bool multipart, const BatchExrOptions& options) {
  ExrBatchWriter writer(outputs, multipart, frame_count, options.encode);
  if (!options.path.empty()) writer.write_as_added(options.path);  // each frame's chunks go to the file as encoded
  BatchExrResult out;
  out.frames = frame_count;
  const auto t0 = Clock::now();

  if (!options.pipelined) {
    std::vector<Frame> frames = produce_all(produce, frame_count);
    const auto t1 = Clock::now();
    out.render_ms = ms_between(t0, t1);
    for (std::size_t i = 0; i < frames.size(); ++i) give_back(renderer, writer.add(i, std::move(frames[i])), options.recycle_bytes);
    const auto a = Clock::now();
    finish(writer, options, out);
    out.assemble_ms = ms_between(a, Clock::now());
    out.encode_ms = out.tail_ms = ms_between(t1, Clock::now());
    out.max_in_flight = frames.size();
    return out;
  }

  const auto t_rendered = run_pipeline(
      renderer, produce, options.recycle_bytes,
      [&](std::size_t camera, Frame&& frame) { return writer.add(camera, std::move(frame)); }, out);
  const auto a = Clock::now();
  finish(writer, options, out);
  const auto t_done = Clock::now();
  out.assemble_ms = ms_between(a, t_done);
  out.encode_ms += out.assemble_ms;
  out.tail_ms = ms_between(t_rendered, t_done);
  return out;
}

BatchExrResult render_batch_exr(Renderer& renderer, const Scene& scene, const BatchExrOptions& options,
                                PhaseTimes* times) {
  return produce_batch_exr(renderer, render_producer(renderer, scene, times), scene.cameras.size(), scene.outputs,
                           scene.batch, options);
}

BatchExrResult produce_frames_exr(Renderer& renderer, const FrameProducer& produce, std::size_t frame_count,
                                  const Outputs& outputs, const FrameFileSink& sink, const BatchExrOptions& options) {
  {  // what encode_exr refuses before looking at a frame is refused before anything renders
    const ExrBatchWriter check(outputs, false, 1, options.encode);
  }
  BatchExrResult out;
  out.frames = frame_count;
  auto encode_one = [&](std::size_t camera, Frame&& frame) {
    std::vector<Frame> one;
    one.push_back(std::move(frame));
    const std::vector<std::uint8_t> bytes = encode_exr(one, outputs, false, options.encode);
    sink(camera, bytes);
    return std::move(one[0]);
  };
  if (!options.pipelined) {
    const auto t0 = Clock::now();
    std::vector<Frame> frames = produce_all(produce, frame_count);
    const auto t1 = Clock::now();
    out.render_ms = ms_between(t0, t1);
    for (std::size_t i = 0; i < frames.size(); ++i) give_back(renderer, encode_one(i, std::move(frames[i])), options.recycle_bytes);
    out.encode_ms = out.tail_ms = ms_between(t1, Clock::now());
    out.max_in_flight = frames.size();
    return out;
  }
  const auto t_rendered = run_pipeline(renderer, produce, options.recycle_bytes, encode_one, out);
  out.tail_ms = ms_between(t_rendered, Clock::now());
  return out;
}

BatchExrResult render_frames_exr(Renderer& renderer, const Scene& scene, const FrameFileSink& sink,
                                 const BatchExrOptions& options, PhaseTimes* times) {
  return produce_frames_exr(renderer, render_producer(renderer, scene, times), scene.cameras.size(), scene.outputs,
                            sink, options);
}

}  // namespace clshade
