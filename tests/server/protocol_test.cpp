// The typed worker protocol (server/worker/protocol.h): every struct survives to_json -> from_json,
// every operation has one name, and replies that are not what the parent expects are refused with
// the offending field named, never read with defaults and never by throwing. Also the workers'
// cache shape (server/lru_cache.h): recency, both bounds, the oversize rules and the counters.
#include <gtest/gtest.h>

#include <set>

#include "render/error.h"
#include "render/image/image_decode.h"
#include "server/json_text.h"
#include "server/lru_cache.h"
#include "server/worker/protocol.h"

using namespace clshade;
using namespace clshade::server;
using namespace clshade::server::protocol;

namespace {

template <class T>
T round_trip(const T& in) {
  T out{};
  std::string why;
  EXPECT_TRUE(from_json(to_json(in), out, why)) << why;
  return out;
}

template <class T>
std::string refusal(const json& j) {
  T out{};
  std::string why;
  EXPECT_FALSE(from_json(j, out, why)) << j.dump();
  return why;
}

TEST(Protocol, OperationNamesAreUniqueAndRoundTrip) {
  std::set<std::string> names;
  for (Op op : {Op::init, Op::mesh_import, Op::scene_check, Op::render, Op::assemble, Op::gbuffer_import, Op::shade,
                Op::preview, Op::drake_render, Op::texture_import, Op::job_frames, Op::scene_import}) {
    EXPECT_TRUE(names.insert(op_name(op)).second) << op_name(op);
    Op back;
    ASSERT_TRUE(op_from_name(op_name(op), &back));
    EXPECT_EQ(back, op);
  }
  Op x;
  EXPECT_FALSE(op_from_name("Render", &x));
  EXPECT_FALSE(op_from_name("", &x));
  const WireMessage m = request_message(RenderRequest{});
  ASSERT_TRUE(request_op(m, &x));
  EXPECT_EQ(x, Op::render);
  EXPECT_EQ(m.header.at("op"), "render");
}

TEST(Protocol, RequestsRoundTrip) {
  InitRequest init;
  init.limits.max_lights = 7;
  init.limits.max_abs_coordinate = 1e9;
  init.limits.max_scene_triangles = 1ull << 40;
  init.store = "/var/lib/clshade";
  init.backend = "reference";
  init.cl_device = "1";
  init.cl_binary_cache = "/srv/clshade-store/cl-binaries";
  init.test_hooks = true;
  init.memory_limit_bytes = 4ull << 30;
  init.drake.lights = "{\"ambient\": [0, 0, 0]}";
  init.drake.depth = "png16";
  init.drake.cache_entries = 3;
  const InitRequest i2 = round_trip(init);
  EXPECT_EQ(i2.drake.lights, init.drake.lights);
  EXPECT_EQ(i2.drake.depth, "png16");
  EXPECT_EQ(i2.drake.cache_entries, 3u);
  EXPECT_EQ(i2.limits.max_lights, 7);
  EXPECT_EQ(i2.limits.max_abs_coordinate, 1e9);
  EXPECT_EQ(i2.limits.max_scene_triangles, 1ull << 40);
  EXPECT_EQ(i2.store, init.store);
  EXPECT_EQ(i2.backend, "reference");
  EXPECT_EQ(i2.cl_device, "1");
  EXPECT_EQ(i2.cl_binary_cache, "/srv/clshade-store/cl-binaries");
  EXPECT_TRUE(i2.test_hooks);
  EXPECT_EQ(i2.memory_limit_bytes, 4ull << 30);

  RenderRequest render;
  render.accept = ImageEncoding::png;
  render.cache_key = "job-1";
  render.hook = "slow:5";
  render.holders = {"jobs/job-1"};
  const RenderRequest r2 = round_trip(render);
  EXPECT_EQ(r2.accept, ImageEncoding::png);
  EXPECT_EQ(r2.cache_key, "job-1");
  EXPECT_EQ(r2.hook, "slow:5");
  EXPECT_EQ(r2.holders, render.holders);
  EXPECT_EQ(round_trip(RenderRequest{}).format, "json");
  SceneCheckRequest scene_check;
  scene_check.holders = {"tenants/alpha"};
  EXPECT_EQ(round_trip(scene_check).holders, scene_check.holders);

  AssembleRequest assemble;
  assemble.files = {"/a/0.exr", "/a/1.exr"};
  assemble.outputs.channels = {OutputChannel::id, OutputChannel::albedo};
  assemble.outputs.pixel_type = PixelType::float32;
  assemble.outputs.compression = "piz";
  const AssembleRequest a2 = round_trip(assemble);
  EXPECT_EQ(a2.files, assemble.files);
  EXPECT_EQ(a2.outputs.channels, assemble.outputs.channels);
  EXPECT_EQ(a2.outputs.pixel_type, PixelType::float32);
  EXPECT_EQ(a2.outputs.compression, "piz");

  JobFramesRequest jf;
  jf.relight = true;
  jf.frames = {2, 3, 9};
  jf.files = {"/s/2.exr", "/s/3.exr", "/s/9.exr"};
  jf.tmp_dir = "/s/tmp";
  jf.cache_key = "job-1";
  jf.hook = "slow:5";
  jf.holders = {"jobs/job-1"};
  const JobFramesRequest jf2 = round_trip(jf);
  EXPECT_TRUE(jf2.relight);
  EXPECT_EQ(jf2.frames, jf.frames);
  EXPECT_EQ(jf2.files, jf.files);
  EXPECT_EQ(jf2.tmp_dir, jf.tmp_dir);
  EXPECT_EQ(jf2.cache_key, jf.cache_key);
  EXPECT_EQ(jf2.hook, jf.hook);
  EXPECT_EQ(jf2.holders, jf.holders);
  json bad_jf = to_json(jf);
  bad_jf["files"].erase(0);
  EXPECT_EQ(refusal<JobFramesRequest>(bad_jf), "/files: must name one file per frame");
  bad_jf = to_json(jf);
  bad_jf["frames"] = {3, 2, 9};
  EXPECT_EQ(refusal<JobFramesRequest>(bad_jf), "/frames/1: must be increasing");
  bad_jf["frames"] = {0, -1, 9};
  EXPECT_EQ(refusal<JobFramesRequest>(bad_jf), "/frames/1: must be an unsigned integer");

  EXPECT_EQ(round_trip(MeshImportRequest{"ply", "crash"}).format, "ply");
  const ShadeRequest shade2 = round_trip(ShadeRequest{ImageEncoding::png, "", {"tenants/beta"}});
  EXPECT_EQ(shade2.accept, ImageEncoding::png);
  EXPECT_EQ(round_trip(ShadeRequest{}).accept, ImageEncoding::exr);
  EXPECT_EQ(shade2.holders, std::vector<std::string>{"tenants/beta"});
  EXPECT_EQ(round_trip(PreviewRequest{"/x.exr"}).file, "/x.exr");
  EXPECT_EQ(round_trip(GbufferImportRequest{"oom"}).hook, "oom");
}

TEST(Protocol, RepliesRoundTrip) {
  RenderReply render;
  render.timings = {{"parse", 1.5}, {"raster", 2.25}, {"custom_phase", 0.125}};
  render.frames = 3;
  render.triangles = 1ull << 33;
  render.pixels = 99;
  render.backend = "opencl";
  render.device = "pthread-cpu";
  render.encoding = ImageEncoding::png;
  render.texture_cache_hits = 4;
  render.texture_cache_misses = 5;
  render.texture_cache_evictions = 6;
  render.worker_ms = 12.5;
  const RenderReply r2 = round_trip(render);
  EXPECT_EQ(r2.worker_ms, 12.5);
  EXPECT_EQ(r2.texture_cache_hits, 4u);
  EXPECT_EQ(r2.texture_cache_misses, 5u);
  EXPECT_EQ(r2.texture_cache_evictions, 6u);
  EXPECT_EQ(r2.timings, render.timings);
  EXPECT_EQ(r2.frames, 3u);
  EXPECT_EQ(r2.triangles, 1ull << 33);
  EXPECT_EQ(r2.pixels, 99u);
  EXPECT_EQ(r2.backend, "opencl");
  EXPECT_EQ(r2.device, "pthread-cpu");
  EXPECT_EQ(r2.encoding, ImageEncoding::png);

  MeshImportReply mesh{"gltf", 5, 6, {-1, 0, 0.5}, {1, 2, 3}, 3, 2, {"/materials/0: a note", "another"}};
  const MeshImportReply m2 = round_trip(mesh);
  EXPECT_EQ(m2.warnings, mesh.warnings);
  EXPECT_EQ(m2.materials, 3u);
  EXPECT_EQ(m2.textures, 2u);
  EXPECT_EQ(m2.format, "gltf");
  EXPECT_EQ(m2.vertices, 5u);
  EXPECT_EQ(m2.triangles, 6u);
  EXPECT_EQ(m2.bounds_min, mesh.bounds_min);
  EXPECT_EQ(m2.bounds_max, mesh.bounds_max);

  SceneCheckReply check;
  check.frames = 4;
  check.width = 640;
  check.height = 480;
  check.batch = true;
  check.triangles = 10;
  check.lights = 2;
  check.pixels = 640 * 480 * 4;
  check.outputs.channels = {OutputChannel::rgba, OutputChannel::p};
  check.meshes = {std::string(64, 'a')};
  const SceneCheckReply c2 = round_trip(check);
  EXPECT_EQ(c2.meshes, check.meshes);
  EXPECT_FALSE(c2.relight);
  check.relight = true;
  check.gbuffers = {std::string(64, 'b')};
  const SceneCheckReply c3 = round_trip(check);
  EXPECT_TRUE(c3.relight);
  EXPECT_EQ(c3.gbuffers, check.gbuffers);
  check.scenes = {std::string(64, 'c')};
  EXPECT_EQ(round_trip(check).scenes, check.scenes);
  EXPECT_EQ(c2.frames, 4u);
  EXPECT_EQ(c2.width, 640);
  EXPECT_TRUE(c2.batch);
  EXPECT_EQ(c2.pixels, check.pixels);
  EXPECT_EQ(c2.outputs.channels, check.outputs.channels);
  EXPECT_EQ(c2.outputs.pixel_type, PixelType::half);

  GbufferImportReply gb{32, 16, {OutputChannel::p, OutputChannel::n, OutputChannel::id, OutputChannel::z}};
  const GbufferImportReply g2 = round_trip(gb);
  EXPECT_EQ(g2.width, 32);
  EXPECT_EQ(g2.height, 16);
  EXPECT_EQ(g2.channels, gb.channels);

  const TextureImportReply t2 = round_trip(TextureImportReply{"jpeg", 640, 480, 3, 8});
  EXPECT_EQ(t2.format, "jpeg");
  EXPECT_EQ(t2.width, 640);
  EXPECT_EQ(t2.height, 480);
  EXPECT_EQ(t2.channels, 3);
  EXPECT_EQ(t2.bits, 8);
  EXPECT_EQ(round_trip(TextureImportRequest{"crash"}).hook, "crash");
  EXPECT_NE(refusal<TextureImportReply>(json{{"format", "png"}, {"width", 1}}), "");

  const SceneImportReply s2 = round_trip(SceneImportReply{"glb", 2, 3, 4, 500, {"a warning"}});
  EXPECT_EQ(s2.format, "glb");
  EXPECT_EQ(s2.cameras, 2u);
  EXPECT_EQ(s2.lights, 3u);
  EXPECT_EQ(s2.objects, 4u);
  EXPECT_EQ(s2.triangles, 500u);
  EXPECT_EQ(s2.warnings, std::vector<std::string>{"a warning"});
  EXPECT_EQ(round_trip(SceneImportRequest{"gltf", "crash"}).format, "gltf");
  EXPECT_EQ(refusal<SceneImportRequest>(json{{"format", "obj"}, {"hook", ""}}), "/format: must be gltf or glb");

  const InitReply i2 = round_trip(InitReply{"reference", "cpu", 4242});
  EXPECT_EQ(i2.pid, 4242);

  const ErrorReply e2 = round_trip(ErrorReply{422, "over_limit", "too many", "/lights", true});
  EXPECT_EQ(e2.status, 422);
  EXPECT_EQ(e2.error, "over_limit");
  EXPECT_EQ(e2.message, "too many");
  EXPECT_EQ(e2.path, "/lights");
  EXPECT_TRUE(e2.restart);
}

TEST(Protocol, MalformedRepliesNameTheField) {
  json good = to_json(RenderReply{});
  json j = good;
  j["frames"] = "three";
  EXPECT_EQ(refusal<RenderReply>(j), "/frames: must be an unsigned integer");
  j = good;
  j.erase("backend");
  EXPECT_EQ(refusal<RenderReply>(j), "/backend: missing");
  j = good;
  j["frames"] = -1;
  EXPECT_EQ(refusal<RenderReply>(j), "/frames: must be an unsigned integer");
  j = good;
  j["frames"] = 2.5;  // no silent float -> integer conversion
  EXPECT_EQ(refusal<RenderReply>(j), "/frames: must be an unsigned integer");
  j = good;
  j["timings"] = {{"raster", "fast"}};
  EXPECT_EQ(refusal<RenderReply>(j), "/timings/raster: must be a number");
  j = good;
  j["worker_ms"] = "slow";
  EXPECT_EQ(refusal<RenderReply>(j), "/worker_ms: must be a number");
  j = good;
  j["encoding"] = "tiff";
  EXPECT_EQ(refusal<RenderReply>(j), "/encoding: must be \"exr\" or \"png\"");
  j = good;
  j["texture_cache"]["evictions"] = -1;
  EXPECT_EQ(refusal<RenderReply>(j), "/texture_cache/evictions: must be an unsigned integer");
  EXPECT_EQ(refusal<RenderReply>(json::array()), "/: must be an object");
  EXPECT_EQ(refusal<RenderReply>(json()), "/: must be an object");

  json check = to_json(SceneCheckReply{});
  check["outputs"]["channels"] = {"rgba", "beauty"};
  EXPECT_EQ(refusal<SceneCheckReply>(check), "/outputs/channels/1: unknown channel");
  check = to_json(SceneCheckReply{});
  check["width"] = 1ull << 40;
  EXPECT_EQ(refusal<SceneCheckReply>(check), "/width: must be a 32-bit integer");

  json mesh = to_json(MeshImportReply{});
  mesh["bounds"] = {{0, 0, 0}};
  EXPECT_EQ(refusal<MeshImportReply>(mesh), "/bounds: must be [min, max]");
  mesh["bounds"] = {{0, 0, 0}, {0, nullptr, 0}};
  EXPECT_EQ(refusal<MeshImportReply>(mesh), "/bounds/1/1: must be a finite number");

  json init = to_json(InitRequest{});
  init["limits"]["max_lights"] = "many";
  EXPECT_EQ(refusal<InitRequest>(init), "/limits/max_lights: must be an integer");

  json err = to_json(ErrorReply{});
  err["status"] = "500";
  EXPECT_EQ(refusal<ErrorReply>(err), "/status: must be an integer");
}

TEST(Protocol, EnvelopeSeparatesAnswersRefusalsAndGarbage) {
  RenderReply reply;
  ErrorReply error;
  std::string why;
  RenderReply sent;
  sent.frames = 2;
  WireMessage m = reply_message(sent, "payload");
  EXPECT_EQ(m.payload, "payload");
  ASSERT_EQ(decode_reply(m, reply, error, why), ReplyKind::ok) << why;
  EXPECT_EQ(reply.frames, 2u);

  m = error_message(ErrorReply{400, "invalid_request", "/width: required", "/width", false});
  ASSERT_EQ(decode_reply(m, reply, error, why), ReplyKind::refused) << why;
  EXPECT_EQ(error.status, 400);
  EXPECT_EQ(error.path, "/width");

  m.header = {{"frames", 2}};  // no "ok"
  EXPECT_EQ(decode_reply(m, reply, error, why), ReplyKind::malformed);
  EXPECT_EQ(why, "/ok: missing or not a boolean");
  m.header = to_json(sent);
  m.header["ok"] = true;
  m.header["frames"] = "three";
  EXPECT_EQ(decode_reply(m, reply, error, why), ReplyKind::malformed);
  EXPECT_EQ(why, "/frames: must be an unsigned integer");
  m.header = {{"ok", false}, {"message", "x"}};  // an error reply without its fields
  EXPECT_EQ(decode_reply(m, reply, error, why), ReplyKind::malformed);
  EXPECT_EQ(why, "/status: missing");
}

// The library's client errors map to one reply each; anything else is not a client error.
TEST(Protocol, LibraryErrorsMapToTheirReplies) {
  const auto req = library_error(RequestError("/camera/fovy", "must be in (0, 180)"));
  ASSERT_TRUE(req.has_value());
  EXPECT_EQ(req->status, 400);
  EXPECT_EQ(req->error, "invalid_request");
  EXPECT_EQ(req->path, "/camera/fovy");
  EXPECT_EQ(req->message, "/camera/fovy: must be in (0, 180)");
  EXPECT_EQ(library_error(RequestError("", "x"))->path, "/");
  const auto cost = library_error(CostError("too many pixels"));
  ASSERT_TRUE(cost.has_value());
  EXPECT_EQ(cost->status, 422);
  EXPECT_EQ(cost->error, "over_limit");
  const auto mesh = library_error(MeshError("obj", "line 3", "bad face"));
  ASSERT_TRUE(mesh.has_value());
  EXPECT_EQ(mesh->status, 422);
  EXPECT_EQ(mesh->error, "invalid_mesh");
  EXPECT_EQ(library_error(ImageError("png", "truncated"))->error, "invalid_texture");
  EXPECT_EQ(library_error(ImageError("png", "65535 x 65535 is over the limit", true))->error, "over_limit");
  EXPECT_EQ(library_error(ImageError("png", "truncated"))->status, 422);
  EXPECT_FALSE(library_error(std::runtime_error("disk on fire")).has_value());
}

// A reply whose text holds bytes that are not UTF-8 still encodes (nlohmann's dump() throws on them:
// that was a worker crash), as valid JSON with U+FFFD in their place.
TEST(Protocol, RepliesEncodeWhateverBytesTheyCarry) {
  const WireMessage m = error_message(ErrorReply{400, "invalid_request", "bad key \xff\xfe here", "/\xff", false});
  EXPECT_THROW((void)m.header.dump(), json::type_error);
  const std::string text = json_text(m.header);
  const json back = json::parse(text);
  EXPECT_EQ(back["message"], "bad key \xEF\xBF\xBD\xEF\xBF\xBD here");
  EXPECT_EQ(back["path"], "/\xEF\xBF\xBD");
  EXPECT_EQ(back["ok"], false);
}

// ---- LruCache (server/lru_cache.h): the worker's mesh, texture, G-buffer and glTF caches ----

TEST(LruCache, KeepsTheMostRecentWithinTheByteBound) {
  LruCache<int> c(100);
  EXPECT_TRUE(c.put("a", 1, 40));
  EXPECT_TRUE(c.put("b", 2, 40));
  ASSERT_NE(c.get("a"), nullptr);  // a is now more recent than b
  EXPECT_EQ(*c.get("a"), 1);
  EXPECT_TRUE(c.put("c", 3, 40));  // 120 bytes: the least recent (b) goes
  EXPECT_EQ(c.get("b"), nullptr);
  EXPECT_EQ(*c.get("a"), 1);
  EXPECT_EQ(*c.get("c"), 3);
  EXPECT_EQ(c.size(), 2u);
  EXPECT_EQ(c.bytes(), 80u);
  EXPECT_EQ(c.hits(), 4u);
  EXPECT_EQ(c.misses(), 1u);
  EXPECT_EQ(c.evictions(), 1u);
}

TEST(LruCache, OversizeValuesAreSkippedOrKeptAlone) {
  LruCache<int> skip(100);
  skip.put("a", 1, 60);
  EXPECT_FALSE(skip.put("big", 2, 101));  // over the bound: not kept, nothing evicted
  EXPECT_EQ(skip.get("big"), nullptr);
  EXPECT_NE(skip.get("a"), nullptr);
  EXPECT_EQ(skip.bytes(), 60u);
  LruCache<int> none(0);  // a bound of 0 keeps none
  EXPECT_FALSE(none.put("a", 1, 1));
  EXPECT_EQ(none.size(), 0u);

  LruCache<int> alone(100, LruOversize::keep_alone);
  alone.put("a", 1, 60);
  alone.put("b", 2, 30);
  EXPECT_TRUE(alone.put("big", 3, 150));  // kept, and everything else goes
  EXPECT_EQ(alone.size(), 1u);
  EXPECT_EQ(alone.bytes(), 150u);
  EXPECT_EQ(*alone.get("big"), 3);
  EXPECT_EQ(alone.evictions(), 2u);
  alone.put("c", 4, 10);  // the next one pushes the oversize entry out
  EXPECT_EQ(alone.get("big"), nullptr);
  EXPECT_EQ(alone.bytes(), 10u);
}

TEST(LruCache, EntryBound) {
  LruCache<std::string> c(1000, LruOversize::skip, 2);
  c.put("a", "x", 1);
  c.put("b", "y", 1);
  c.put("c", "z", 1);
  EXPECT_EQ(c.size(), 2u);
  EXPECT_EQ(c.get("a"), nullptr);
  EXPECT_EQ(*c.get("c"), "z");
  LruCache<int> zero(1000, LruOversize::skip, 0);  // 0 entries keeps none
  EXPECT_FALSE(zero.put("a", 1, 1));
  EXPECT_EQ(zero.size(), 0u);
}

}  // namespace
