// Tests of the Drake render-server protocol pieces that need no sockets: multipart/form-data
// splitting (server/http/multipart.h), the form rules (read_drake_form), the sensor images
// (render/image/sensor_images.h, tiff.h) and DrakeRenderer on a glTF written the way Drake's
// client writes it (VTK's exporter: a "Renderer Node" root, a camera node, label colours).
#include "server/drake/drake_protocol.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include <png.h>

#include "render/error.h"
#include "render/renderer.h"
#include "render/image/sensor_images.h"
#include "render/image/tiff.h"
#include "server/store/sha256.h"
#include "server/worker/protocol.h"
#include "tests/scene/gltf_builder.h"

namespace clshade::server {
namespace {

using json = nlohmann::json;

std::string form(const std::vector<std::pair<std::string, std::string>>& fields, const std::string& boundary = "XyZ") {
  std::string body = "preamble\r\n";
  for (const auto& [name, value] : fields) {
    body += "--" + boundary + "\r\n";
    if (name == "scene")
      body += "Content-Disposition: form-data; name=\"scene\"; filename=\"1-color.gltf\"\r\nContent-Type: model/gltf+json\r\n\r\n";
    else
      body += "Content-Disposition: form-data; name=\"" + name + "\"\r\n\r\n";
    body += value + "\r\n";
  }
  return body + "--" + boundary + "--\r\n";
}

TEST(Multipart, SplitsPartsAndReadsTheBoundary) {
  EXPECT_EQ(multipart_boundary("multipart/form-data; boundary=XyZ"), "XyZ");
  EXPECT_EQ(multipart_boundary("Multipart/Form-Data; charset=utf-8; boundary=\"a b:c\""), "a b:c");
  EXPECT_THROW(multipart_boundary("application/json"), MultipartError);
  EXPECT_THROW(multipart_boundary("multipart/form-data"), MultipartError);
  EXPECT_THROW(multipart_boundary("multipart/form-data; boundary=" + std::string(71, 'a')), MultipartError);
  const std::string body = form({{"a", "1"}, {"scene", "{\r\n--XY}"}, {"empty", ""}});
  const auto parts = parse_multipart(body, "XyZ");
  ASSERT_EQ(parts.size(), 3u);
  EXPECT_EQ(parts[0].name, "a");
  EXPECT_EQ(parts[0].data, "1");
  EXPECT_EQ(parts[1].name, "scene");
  EXPECT_EQ(parts[1].filename, "1-color.gltf");
  EXPECT_EQ(parts[1].content_type, "model/gltf+json");
  EXPECT_EQ(parts[1].data, "{\r\n--XY}");  // a near-delimiter inside the data is data
  EXPECT_EQ(parts[2].data, "");
}

TEST(Multipart, MalformedBodiesAreShortErrors) {
  auto err = [](const std::string& body) {
    try {
      parse_multipart(body, "XyZ");
    } catch (const MultipartError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(err("no delimiter at all"), "malformed multipart body: no boundary delimiter");
  EXPECT_EQ(err("--XyZ\r\nContent-Disposition: form-data; name=\"a\"\r\n\r\n1"),
            "malformed multipart body: part \"a\" is not terminated");
  EXPECT_EQ(err("--XyZ\r\nContent-Disposition: form-data\r\n\r\n1\r\n--XyZ--"), "a part has no name");
  EXPECT_EQ(err("--XyZ\r\nContent-Type: text/plain\r\n\r\n1\r\n--XyZ--"), "a part has no Content-Disposition header");
  EXPECT_EQ(err("--XyZ\r\nContent-Disposition: attachment; name=\"a\"\r\n\r\n1\r\n--XyZ--"),
            "a part's Content-Disposition is not form-data");
  EXPECT_EQ(err(form({{"a", "1"}, {"a", "2"}})), "form field \"a\" given twice");
  EXPECT_EQ(err("--XyZgarbage"), "malformed multipart body: a delimiter is not followed by CRLF");
  EXPECT_EQ(err("--XyZ\r\nContent-Disposition: form-data; name=\"a" + std::string(9000, 'x') + "\"\r\n\r\n1\r\n--XyZ--"),
            "malformed multipart body: part headers not terminated within 8192 bytes");
  std::string many;
  for (int i = 0; i < 65; ++i) many += "--XyZ\r\nContent-Disposition: form-data; name=\"f" + std::to_string(i) + "\"\r\n\r\nv\r\n";
  EXPECT_EQ(err(many + "--XyZ--"), "more than 64 parts in the form");
}

// The fields Drake's client sends (std::to_string formatting), for a scene text.
std::vector<std::pair<std::string, std::string>> drake_fields(const std::string& scene, const std::string& type) {
  std::vector<std::pair<std::string, std::string>> f = {
      {"center_x", "30.500000"}, {"center_y", "20.250000"}, {"far", "10.000000"},     {"focal_x", "50.000000"},
      {"focal_y", "45.000000"},  {"fov_x", "1.138626"},     {"fov_y", "0.979915"},    {"height", "48"},
      {"image_type", type},      {"near", "0.010000"},      {"scene_sha256", sha256_hex(scene)},
      {"submit", "Render"},      {"width", "64"},           {"scene", scene}};
  if (type == "depth") {
    f.push_back({"min_depth", "0.100000"});
    f.push_back({"max_depth", "5.000000"});
  }
  return f;
}

std::string form_error(const std::vector<std::pair<std::string, std::string>>& fields) {
  const std::string body = form(fields);
  std::string_view scene;
  try {
    read_drake_form(parse_multipart(body, "XyZ"), Limits{}, &scene);
  } catch (const DrakeError& e) {
    return std::to_string(e.status()) + " " + e.what();
  }
  return "no error";
}

auto without(std::vector<std::pair<std::string, std::string>> f, const std::string& name) {
  std::erase_if(f, [&](const auto& p) { return p.first == name; });
  return f;
}
auto with(std::vector<std::pair<std::string, std::string>> f, const std::string& name, const std::string& value) {
  for (auto& p : f)
    if (p.first == name) p.second = value;
  return f;
}

TEST(DrakeForm, ReadsEveryFieldAndChecksTheRules) {
  const std::string scene = "{\"asset\":{\"version\":\"2.0\"}}";
  const std::string body = form(drake_fields(scene, "depth"));
  std::string_view got;
  const DrakeRequest r = read_drake_form(parse_multipart(body, "XyZ"), Limits{}, &got);
  EXPECT_EQ(r.image_type, DrakeImageType::depth);
  EXPECT_EQ(r.width, 64);
  EXPECT_EQ(r.height, 48);
  EXPECT_EQ(r.center_x, 30.5);
  EXPECT_EQ(r.focal_y, 45);
  EXPECT_EQ(r.near, 0.01);
  EXPECT_EQ(r.min_depth, 0.1);
  EXPECT_EQ(r.max_depth, 5);
  EXPECT_EQ(got, scene);
  // Through the worker protocol and back: every field survives.
  protocol::DrakeRenderRequest call{r, "hook"};
  protocol::DrakeRenderRequest back;
  std::string why;
  ASSERT_TRUE(protocol::from_json(protocol::to_json(call), back, why)) << why;
  EXPECT_EQ(protocol::to_json(back), protocol::to_json(call));
  json broken = protocol::to_json(call);
  broken["image_type"] = "normals";
  EXPECT_FALSE(protocol::from_json(broken, back, why));
  EXPECT_EQ(why, "/image_type: must be color, depth or label");

  const auto c = drake_fields(scene, "color");
  EXPECT_EQ(form_error(c), "no error");
  EXPECT_EQ(form_error(without(c, "focal_x")), "400 missing form field focal_x");
  EXPECT_EQ(form_error(without(c, "scene")), "400 missing form field scene (the glTF file)");
  EXPECT_EQ(form_error(with(c, "image_type", "normals")), "400 image_type='normals' is not one of color, depth, label");
  EXPECT_EQ(form_error(with(c, "width", "0")), "400 form field width='0' must be an integer in [1, 16384]");
  EXPECT_EQ(form_error(with(c, "width", "64.5")), "400 form field width='64.5' must be an integer in [1, 16384]");
  EXPECT_EQ(form_error(with(c, "near", "nan")), "400 form field near='nan' is not a finite decimal number");
  EXPECT_EQ(form_error(with(c, "far", "0.001")), "400 form field far must be greater than near");
  EXPECT_EQ(form_error(with(c, "focal_y", "-3")), "400 form field focal_y must be > 0");
  EXPECT_EQ(form_error(with(c, "scene_sha256", std::string(64, 'a'))),
            "400 scene_sha256 " + std::string(64, 'a') + " does not match the uploaded scene (its SHA-256 is " +
                sha256_hex(scene) + "): the upload is incomplete or corrupt");
  EXPECT_EQ(form_error(with(c, "scene_sha256", "ABC")), "400 scene_sha256 must be 64 lowercase hex digits");
  auto extra = c;
  extra.push_back({"exposure", "1"});
  EXPECT_EQ(form_error(extra), "400 unknown form field 'exposure'");
  auto stray = c;
  stray.push_back({"min_depth", "0.1"});
  EXPECT_EQ(form_error(stray), "400 min_depth and max_depth are only for image_type=depth");
  const auto d = drake_fields(scene, "depth");
  EXPECT_EQ(form_error(without(d, "max_depth")), "400 missing form field max_depth");
  EXPECT_EQ(form_error(with(d, "max_depth", "0.05")), "400 form field max_depth must be greater than min_depth");
}

// ---------------------------------------------------------------------------------------------
// Sensor images.

Frame frame_2x2() {
  Frame f;
  f.width = 2;
  f.height = 2;
  f.z = {0.05f, 1.2345f, 7.0f, std::numeric_limits<float>::infinity()};
  f.id = {0, 1, kEmptyId, 1};
  f.rgba = {0.0f, 0.5f, 1.0f, 2.0f,  0.0031308f, 0.2140f, 0.0f, 0.0f,  0, 0, 0, 0,  1, 1, 0.5f, 0};
  return f;
}

TEST(SensorImages, ColourToneMapDepthRulesAndLabels) {
  const Frame f = frame_2x2();
  const Rgba8Image c = color_image(f);
  // sRGB of 0, 0.5, 1, 2 (clamped): 0, 188 (1.055 * 0.5^(1/2.4) - 0.055 = 0.7354 -> 187.5 -> 188), 255, 255.
  EXPECT_EQ(c.pixels[0], 0);
  EXPECT_EQ(c.pixels[4], 188);
  EXPECT_EQ(c.pixels[8], 255);
  EXPECT_EQ(c.pixels[12], 255);
  EXPECT_EQ(c.pixels[1], 10);   // G of pixel 0: 12.92 * 0.0031308 = 0.04045 -> 10.3 -> 10
  EXPECT_EQ(c.pixels[5], 127);  // 1.055 * 0.2140^(1/2.4) - 0.055 = 0.49994 -> 127.48 -> 127
  EXPECT_EQ(c.pixels[3], 255);  // A
  EXPECT_EQ(c.pixels[11], 128);  // A = 0.5
  EXPECT_EQ(c.pixels[15], 0);
  EXPECT_EQ(color_image(f, 1.0).pixels[4], 255);  // exposure +1 EV: 0.5 -> 1
  EXPECT_EQ(color_image(f, 0.0, false).pixels[4], 128);  // linear bytes: 0.5 * 255 = 127.5 -> 128
  EXPECT_EQ(color_image(f, 0.0, false).pixels[5], 55);   // 0.2140 * 255 = 54.6 -> 55

  const auto m = depth_image_m(f, 0.1, 5.0);
  EXPECT_EQ(m[0], 0.0f);  // nearer than min_depth: too close
  EXPECT_EQ(m[1], 1.2345f);
  EXPECT_EQ(m[2], std::numeric_limits<float>::infinity());  // beyond max_depth: too far
  EXPECT_EQ(m[3], std::numeric_limits<float>::infinity());  // no surface
  const auto mm = depth_image_mm(f, 0.1, 70.0);
  EXPECT_EQ(mm[0], 0);
  EXPECT_EQ(mm[1], 1235);  // round(1234.5): half away from zero
  EXPECT_EQ(mm[2], 7000);
  EXPECT_EQ(mm[3], 65535);

  const Rgba8Image l = label_image(f, {{44, 1, 0}, {5, 0, 0}}, {255, 255, 255});
  EXPECT_EQ(std::vector<std::uint8_t>(l.pixels.begin(), l.pixels.begin() + 4), (std::vector<std::uint8_t>{44, 1, 0, 255}));
  EXPECT_EQ(l.pixels[4], 5);
  EXPECT_EQ(l.pixels[8], 255);  // empty: white
  EXPECT_EQ(l.pixels[9], 255);
  EXPECT_THROW(label_image(f, {{1, 2, 3}}, {255, 255, 255}), std::invalid_argument);
}

// srgb_byte (a threshold table) against the formula it replaces: every 64th float bit pattern from
// 0 to just above 1, and a few ulps around every threshold, where the two could disagree.
TEST(SensorImages, SrgbByteTableEqualsTheFormula) {
  auto formula = [](float v) -> int {
    const float s = linear_to_srgb(v);
    if (!(s > 0.0f)) return 0;
    if (s >= 1.0f) return 255;
    return int(std::lround(s * 255.0f));
  };
  std::size_t checked = 0;
  for (std::uint32_t bits = 0; bits <= 0x3F800100u; bits += 64) {
    float v;
    std::memcpy(&v, &bits, sizeof v);
    ASSERT_EQ(int(srgb_byte(v)), formula(v)) << v;
    ++checked;
  }
  for (int b = 1; b < 256; ++b) {
    // The first float of byte b: found by walking up from the largest float below it.
    float v = 0.0f;
    std::uint32_t lo = 0, hi = 0x3F800000u;
    while (lo < hi) {
      const std::uint32_t mid = lo + (hi - lo) / 2;
      std::memcpy(&v, &mid, sizeof v);
      if (formula(v) >= b) hi = mid;
      else lo = mid + 1;
    }
    for (std::uint32_t bits = lo - 3; bits <= lo + 3; ++bits) {
      std::memcpy(&v, &bits, sizeof v);
      ASSERT_EQ(int(srgb_byte(v)), formula(v)) << "byte " << b << " at " << v;
      ++checked;
    }
  }
  EXPECT_EQ(srgb_byte(-1.0f), 0);
  EXPECT_EQ(srgb_byte(std::numeric_limits<float>::quiet_NaN()), 0);
  EXPECT_EQ(srgb_byte(7.0f), 255);
  EXPECT_GT(checked, 16000000u);
}

TEST(SensorImages, FloatTiffRoundTrip) {
  std::vector<float> px(97 * 70);
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = float(i) * 0.001f;
  px[5] = std::numeric_limits<float>::infinity();
  px[6] = 0.0f;
  const auto bytes = encode_tiff_float(97, 70, px.data());
  ASSERT_GE(bytes.size(), 97u * 70u * 4u);
  EXPECT_TRUE((bytes[0] == 'I' && bytes[1] == 'I') || (bytes[0] == 'M' && bytes[1] == 'M'));
  int w = 0, h = 0;
  const auto back = decode_tiff_float(bytes, &w, &h);
  EXPECT_EQ(w, 97);
  EXPECT_EQ(h, 70);
  EXPECT_EQ(back, px);
  EXPECT_THROW(decode_tiff_float(std::vector<std::uint8_t>{1, 2, 3}, &w, &h), std::runtime_error);
}

// A scene as Drake's client writes it: a "Renderer Node" root holding the geometry and the camera
// node (glTF axes), materials holding the diffuse colour (colour, depth) or the label colour.
std::string drake_style_scene(bool label) {
  testing_gltf::Builder b;
  b.doc["materials"] = {{{"pbrMetallicRoughness",
                          {{"baseColorFactor", label ? json{44 / 255.0, 1 / 255.0, 0, 1} : json{0.9, 0.1, 0.1, 1}},
                           {"metallicFactor", 0},
                           {"roughnessFactor", 1}}}}};
  b.doc["cameras"] = {{{"type", "perspective"},
                       {"perspective", {{"aspectRatio", 4.0 / 3}, {"yfov", 0.9}, {"zfar", 10}, {"znear", 0.01}}}}};
  const int box = b.node({{"mesh", b.box_mesh(0)}, {"matrix", {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}}}, false);
  const int cam = b.node({{"camera", 0}, {"matrix", {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 3, 1}}}, false);
  b.node({{"name", "Renderer Node"}, {"children", {box, cam}}});
  const testing_gltf::Bytes bytes = b.gltf();
  return std::string(bytes.begin(), bytes.end());
}

DrakeRequest drake_request(DrakeImageType t, const std::string& scene) {
  DrakeRequest r;
  r.image_type = t;
  r.width = 64;
  r.height = 48;
  r.near = 0.01;
  r.far = 10;
  r.focal_x = r.focal_y = 50;
  r.fov_x = r.fov_y = 1;
  r.center_x = 31.5;  // the image centre in Drake's (OpenCV's) pixel convention
  r.center_y = 23.5;
  r.min_depth = 0.1;
  r.max_depth = 5;
  r.scene_sha256 = sha256_hex(scene);
  return r;
}

Rgba8Image decode_png_rgba(const std::string& bytes) {
  png_image img{};
  img.version = PNG_IMAGE_VERSION;
  EXPECT_TRUE(png_image_begin_read_from_memory(&img, bytes.data(), bytes.size()));
  img.format = PNG_FORMAT_RGBA;
  Rgba8Image out;
  out.width = int(img.width);
  out.height = int(img.height);
  out.pixels.resize(PNG_IMAGE_SIZE(img));
  EXPECT_TRUE(png_image_finish_read(&img, nullptr, out.pixels.data(), 0, nullptr));
  return out;
}

TEST(DrakeRenderer, ColourDepthAndLabelOfADrakeStyleScene) {
  const auto renderer = make_reference_renderer();
  DrakeRenderer drake(*renderer, DrakeOptions{default_drake_rig(), DrakeDepthFormat::tiff32, 2, 1u << 30}, Limits{});
  const std::string colour_scene = drake_style_scene(false), label_scene = drake_style_scene(true);
  // The unit box 3 in front of the camera: the image centre sees its front face at depth 2.5; with
  // f = 50 px its half-width 0.5 spans 0.5 * 50 / 2.5 = 10 pixels, so (2, 2) is background.
  const std::size_t centre = 24 * 64 + 32, corner = 2 * 64 + 2;

  const DrakeImage label = drake.render(drake_request(DrakeImageType::label, label_scene), label_scene);
  EXPECT_EQ(label.content_type, "image/png");
  const Rgba8Image l = decode_png_rgba(label.bytes);
  ASSERT_EQ(l.width, 64);
  EXPECT_EQ((std::vector<int>{l.pixels[4 * centre], l.pixels[4 * centre + 1], l.pixels[4 * centre + 2]}),
            (std::vector<int>{44, 1, 0}));
  EXPECT_EQ((std::vector<int>{l.pixels[4 * corner], l.pixels[4 * corner + 1], l.pixels[4 * corner + 2]}),
            (std::vector<int>{255, 255, 255}));

  const DrakeImage depth = drake.render(drake_request(DrakeImageType::depth, colour_scene), colour_scene);
  EXPECT_EQ(depth.content_type, "image/tiff");
  int w = 0, h = 0;
  const auto d = decode_tiff_float(std::vector<std::uint8_t>(depth.bytes.begin(), depth.bytes.end()), &w, &h);
  ASSERT_EQ(w, 64);
  EXPECT_NEAR(d[centre], 2.5f, 1e-5f);
  EXPECT_EQ(d[corner], std::numeric_limits<float>::infinity());
  EXPECT_FALSE(depth.cache_hit);

  const DrakeImage colour = drake.render(drake_request(DrakeImageType::color, colour_scene), colour_scene);
  EXPECT_TRUE(colour.cache_hit);  // the depth request parsed this very scene
  const Rgba8Image c = decode_png_rgba(colour.bytes);
  // Lit head-on by the camera light: kd + ks = 0.9 + 0.04 -> 1.055 * 0.94^(1/2.4) - 0.055 = 0.9731 -> 248;
  // 0.1 + 0.04 -> 0.4100 -> 105; alpha 255.
  EXPECT_EQ(c.pixels[4 * centre], 248);
  EXPECT_EQ(c.pixels[4 * centre + 1], 105);
  EXPECT_EQ(c.pixels[4 * centre + 3], 255);
  // The background: RenderEngineVtk's (204, 229, 255).
  EXPECT_EQ((std::vector<int>{c.pixels[4 * corner], c.pixels[4 * corner + 1], c.pixels[4 * corner + 2]}),
            (std::vector<int>{204, 229, 255}));

  auto no_camera = drake_style_scene(false);
  const auto at = no_camera.find("\"camera\":0");
  ASSERT_NE(at, std::string::npos);
  no_camera.replace(at, 10, "\"name\":\"x\"");
  try {
    drake.render(drake_request(DrakeImageType::color, no_camera), no_camera);
    ADD_FAILURE() << "a scene without a camera node was rendered";
  } catch (const DrakeError& e) {
    EXPECT_EQ(e.status(), 400);
    EXPECT_STREQ(e.what(), "the scene has no node with camera 0 (RenderEngineGltfClient always writes one)");
  }
  const std::string not_gltf = "this is not a glTF file";
  EXPECT_THROW(drake.render(drake_request(DrakeImageType::color, not_gltf), not_gltf), MeshError);
}

// A textured mesh as Drake's client sends one (VTK's exporter: the image inline as a data: URI, a
// repeat / trilinear sampler, metallicFactor 0): the colour image shows the texture, the label image
// stays the flat label colour (textures are not sampled for labels or depth).
TEST(DrakeRenderer, TexturedMeshShowsItsTextureInColourOnly) {
  const auto renderer = make_reference_renderer();
  DrakeRenderer drake(*renderer, DrakeOptions{default_drake_rig(), DrakeDepthFormat::tiff32, 2, 1u << 30}, Limits{});
  auto scene = [](bool label) {
    testing_gltf::Builder b;
    const int tex = b.texture(b.image(testing_gltf::png_4x4(), "image/png", true),
                              b.sampler({{"magFilter", 9729}, {"minFilter", 9987}, {"wrapS", 10497}, {"wrapT", 10497}}));
    const int mat = label ? b.material(-1, {44 / 255.0, 1 / 255.0, 0, 1}) : b.material(tex);
    b.doc["cameras"] = {{{"type", "perspective"}, {"perspective", {{"yfov", 0.9}, {"zfar", 10}, {"znear", 0.01}}}}};
    const int quad = b.node({{"mesh", b.quad_mesh(mat)}}, false);
    const int cam = b.node({{"camera", 0}, {"translation", {0, 0, 3}}}, false);
    b.node({{"name", "Renderer Node"}, {"children", {quad, cam}}});
    const testing_gltf::Bytes bytes = b.gltf();
    return std::string(bytes.begin(), bytes.end());
  };
  const std::string colour_scene = scene(false), label_scene = scene(true);
  // The quad's half-width 1 at depth 3 spans 50 / 3 = 16.7 pixels: (24, 16) sees uv (0.25, 0.25) of
  // texel (1, 1) = sRGB (90, 90, 180), bluish; (40, 32) uv (0.75, 0.75) of texel (3, 3) = (230, 250, 40), yellow.
  const std::size_t bluish = 16 * 64 + 24, yellow = 32 * 64 + 40;
  const Rgba8Image c = decode_png_rgba(drake.render(drake_request(DrakeImageType::color, colour_scene), colour_scene).bytes);
  EXPECT_GT(c.pixels[4 * bluish + 2], c.pixels[4 * bluish] + 40) << "blue over red in texel (1, 1)";
  EXPECT_GT(c.pixels[4 * yellow], c.pixels[4 * yellow + 2] + 80) << "red over blue in texel (3, 3)";
  EXPECT_GT(c.pixels[4 * yellow + 1], c.pixels[4 * yellow + 2] + 80) << "green over blue in texel (3, 3)";
  const Rgba8Image l = decode_png_rgba(drake.render(drake_request(DrakeImageType::label, label_scene), label_scene).bytes);
  for (std::size_t i : {bluish, yellow})
    EXPECT_EQ((std::vector<int>{l.pixels[4 * i], l.pixels[4 * i + 1], l.pixels[4 * i + 2]}), (std::vector<int>{44, 1, 0}));
  // Depth of the textured scene: the quad at 3 everywhere it covers.
  const DrakeImage depth = drake.render(drake_request(DrakeImageType::depth, colour_scene), colour_scene);
  int w = 0, h = 0;
  const auto d = decode_tiff_float(std::vector<std::uint8_t>(depth.bytes.begin(), depth.bytes.end()), &w, &h);
  EXPECT_NEAR(d[bluish], 3.0f, 1e-5f);
}

}  // namespace
}  // namespace clshade::server
