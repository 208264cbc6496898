// Tests of render/image/exr.h: bit-exact round trips, every compression, multi-part batches, header
// attributes and matrix convention, the untrusted read policy against hostile files, and exrheader.
// OpenEXR is used directly only to craft files encode_exr never writes (tiled, odd channels).
#include "render/image/exr.h"

#include <gtest/gtest.h>

#include <fstream>
#include <iterator>

#include <ImfChannelList.h>
#include <ImfCheckFile.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfMatrixAttribute.h>
#include <ImfMultiPartInputFile.h>
#include <ImfOutputFile.h>
#include <ImfPreviewImage.h>
#include <ImfStandardAttributes.h>
#include <ImfStdIO.h>
#include <ImfTiledOutputFile.h>
#include <Imath/half.h>
#include <openexr.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <optional>
#include <random>
#include <set>
#include <string>

#include <unistd.h>

#include <glm/gtc/matrix_transform.hpp>

#include "render/image/compare.h"
#include "render/image/half.h"

namespace clshade {
namespace {

const Outputs kAllFloat{{OutputChannel::rgba, OutputChannel::z, OutputChannel::n, OutputChannel::p,
                         OutputChannel::albedo, OutputChannel::id, OutputChannel::uv},
                        PixelType::float32,
                        "zip"};

Outputs with(Outputs o, PixelType pt, const std::string& compression) {
  o.pixel_type = pt;
  o.compression = compression;
  return o;
}

std::string out_dir() {
  const char* env = std::getenv("CLSHADE_TEST_OUT");
  std::filesystem::path p = env ? env : testing::TempDir();
  p /= "exr_test";
  std::filesystem::create_directories(p);
  return p.string();
}

std::vector<std::uint8_t> file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// A frame with every plane filled: random values (noisy = true) or smooth gradients.
Frame make_frame(int w, int h, unsigned seed, bool noisy = true) {
  Frame f;
  f.width = w;
  f.height = h;
  const std::size_t n = f.pixel_count();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-4.0f, 4.0f);
  auto value = [&](std::size_t i, int plane) {
    if (noisy) return u(rng);
    const float x = float(i % std::size_t(w)) / float(w), y = float(i / std::size_t(w)) / float(h);
    return 0.25f + 0.5f * x + 0.2f * y + 0.05f * float(plane);
  };
  auto fill = [&](std::vector<float>& v, int planes) {
    v.resize(std::size_t(planes) * n);
    for (int c = 0; c < planes; ++c)
      for (std::size_t i = 0; i < n; ++i) v[std::size_t(c) * n + i] = value(i, c);
  };
  fill(f.rgba, 4);
  fill(f.z, 1);
  for (auto& z : f.z) z = std::abs(z) + 0.5f;
  f.z[0] = std::numeric_limits<float>::infinity();  // empty pixel
  fill(f.normal, 3);
  fill(f.position, 3);
  fill(f.albedo, 3);
  fill(f.uv, 2);
  f.id.resize(n);
  for (std::size_t i = 0; i < n; ++i) f.id[i] = std::uint32_t(rng());
  f.id[1] = kEmptyId;
  f.world_to_camera = glm::mat4(glm::lookAt(glm::dvec3(1, 2, 5), glm::dvec3(0, 0.5, 0), glm::dvec3(0, 1, 0)));
  f.world_to_ndc = glm::mat4(glm::perspective(0.9, 1.5, 0.1, 50.0)) * f.world_to_camera;
  f.attributes = {{"backend", "reference"}, {"device", "cpu (test)"}};
  return f;
}

bool bits_equal(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

std::vector<float> quantized(const std::vector<float>& v) {
  std::vector<float> q(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) q[i] = float(Imath::half(v[i]));
  return q;
}

ExrReadPolicy untrusted() {
  ExrReadPolicy p;
  p.untrusted = true;
  return p;
}

// Expects decode_exr to throw std::runtime_error whose message contains `needle`.
void expect_read_error(const std::vector<std::uint8_t>& bytes, const ExrReadPolicy& policy, const std::string& needle) {
  try {
    decode_exr(bytes, policy);
    ADD_FAILURE() << "expected an error containing \"" << needle << "\"";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

std::vector<std::uint8_t> to_bytes(const std::string& s) { return std::vector<std::uint8_t>(s.begin(), s.end()); }

TEST(ExrRoundTrip, FloatAndUintBitExact) {
  const Frame f = make_frame(7, 5, 1);
  for (const std::string comp : {"none", "zip"}) {
    const auto bytes = encode_exr({f}, with(kAllFloat, PixelType::float32, comp), false);
    const auto back = decode_exr(bytes, {});
    ASSERT_EQ(back.size(), 1u);
    const Frame& g = back[0];
    EXPECT_EQ(g.width, 7);
    EXPECT_EQ(g.height, 5);
    EXPECT_TRUE(bits_equal(g.rgba, f.rgba)) << comp;
    EXPECT_TRUE(bits_equal(g.z, f.z)) << comp;
    EXPECT_TRUE(bits_equal(g.normal, f.normal)) << comp;
    EXPECT_TRUE(bits_equal(g.position, f.position)) << comp;
    EXPECT_TRUE(bits_equal(g.albedo, f.albedo)) << comp;
    EXPECT_TRUE(bits_equal(g.uv, f.uv)) << comp;
    EXPECT_EQ(g.id, f.id) << comp;
    EXPECT_TRUE(std::isinf(g.z[0]));
  }
}

TEST(ExrRoundTrip, HalfWithinHalfPrecisionAndExactAfterQuantization) {
  const Frame f = make_frame(9, 4, 2);
  const Outputs o = with(kAllFloat, PixelType::half, "zip");
  const Frame g = decode_exr(encode_exr({f}, o, false), {}).at(0);
  EXPECT_TRUE(bits_equal(g.rgba, quantized(f.rgba)));  // widened half is exactly the rounded value
  EXPECT_TRUE(bits_equal(g.albedo, quantized(f.albedo)));
  for (std::size_t i = 0; i < f.rgba.size(); ++i) EXPECT_NEAR(g.rgba[i], f.rgba[i], std::abs(f.rgba[i]) * 0x1p-11f);
  EXPECT_TRUE(bits_equal(g.z, f.z));  // Z, N, P stay FLOAT even with pixel_type half
  EXPECT_TRUE(bits_equal(g.normal, f.normal));
  // Once quantized, a second trip changes nothing.
  const Frame h = decode_exr(encode_exr({g}, o, false), {}).at(0);
  EXPECT_TRUE(bits_equal(h.rgba, g.rgba));
  EXPECT_TRUE(bits_equal(h.albedo, g.albedo));
  // Channel types in the file.
  const auto info = inspect_exr(encode_exr({f}, o, false)).at(0);
  std::map<std::string, std::string> types;
  for (const auto& c : info.channels) types[c.name] = c.type;
  EXPECT_EQ(types["R"], "half");
  EXPECT_EQ(types["albedo.G"], "half");
  EXPECT_EQ(types["Z"], "float");
  EXPECT_EQ(types["N.Y"], "float");
  EXPECT_EQ(types["P.Z"], "float");
  EXPECT_EQ(types["id"], "uint");
  EXPECT_EQ(types["UV.U"], "float");  // UV stays FLOAT too
  EXPECT_EQ(types["UV.V"], "float");
  EXPECT_EQ(types.size(), 17u);
}

// ---- Host binary16 conversions (render/half.h) against Imath::half, an independent implementation ----

TEST(HalfConversion, WidensEveryHalfLikeImath) {
  for (std::uint32_t b = 0; b <= 0xFFFFu; ++b) {
    Imath::half h;
    h.setBits(std::uint16_t(b));
    const float want = float(h), got = half_to_float(std::uint16_t(b));
    if (std::isnan(want)) {
      ASSERT_TRUE(std::isnan(got)) << std::hex << b;
    } else {
      ASSERT_EQ(std::memcmp(&want, &got, 4), 0) << std::hex << b << ": " << got << " vs " << want;
    }
  }
}

// Every exponent/sign/top-fraction pattern (the upper 16 bits) with the low bits that decide
// rounding: zero, the tie at bit 12 and its neighbours, all ones, and a few random ones.
TEST(HalfConversion, RoundsLikeImathOverAFloatSweep) {
  std::mt19937 rng(7);
  const std::uint32_t lows[] = {0x0000, 0x0001, 0x0FFF, 0x1000, 0x1001, 0x1FFF, 0x2000, 0x3000, 0x7FFF, 0x8000, 0xFFFF};
  std::size_t checked = 0;
  for (std::uint32_t hi = 0; hi <= 0xFFFFu; ++hi) {
    std::uint32_t extra[4];
    for (auto& e : extra) e = rng() & 0xFFFFu;
    auto check = [&](std::uint32_t lo) {
      const std::uint32_t bits = (hi << 16) | lo;
      float f;
      std::memcpy(&f, &bits, 4);
      const Imath::half want(f);
      const std::uint16_t got = float_to_half(f);
      ++checked;
      if (want.isNan()) {
        ASSERT_TRUE((got & 0x7C00u) == 0x7C00u && (got & 0x3FFu) != 0) << std::hex << bits;
      } else {
        ASSERT_EQ(got, want.bits()) << std::hex << "float bits " << bits << " (" << f << ")";
      }
    };
    for (std::uint32_t lo : lows) check(lo);
    for (std::uint32_t lo : extra) check(lo);
  }
  EXPECT_EQ(checked, std::size_t(65536) * 15);
}

// A frame whose colour arrives packed (as the OpenCL backend delivers pixel_type half) encodes to
// the same file as the same frame with float colour; a float request cannot take packed colour.
TEST(ExrRoundTrip, PackedHalfColourEncodesLikeFloatColour) {
  const Frame f = make_frame(13, 6, 4);
  Frame packed = f;
  packed.rgba.clear();
  packed.albedo.clear();
  for (float v : f.rgba) packed.rgba_half.push_back(float_to_half(v));
  for (float v : f.albedo) packed.albedo_half.push_back(float_to_half(v));
  const Outputs o = with(kAllFloat, PixelType::half, "zip");
  EXPECT_EQ(encode_exr({packed}, o, false), encode_exr({f}, o, false));
  EXPECT_THROW(encode_exr({packed}, with(kAllFloat, PixelType::float32, "zip"), false), std::invalid_argument);
  Frame short_planes = packed;
  short_planes.rgba_half.pop_back();
  EXPECT_THROW(encode_exr({short_planes}, o, false), std::invalid_argument);
  // widen_halves gives back exactly the quantized floats, and drops the halves.
  Frame widened = packed;
  widen_halves(widened);
  EXPECT_TRUE(widened.rgba_half.empty() && widened.albedo_half.empty());
  EXPECT_TRUE(bits_equal(widened.rgba, quantized(f.rgba)));
  EXPECT_TRUE(bits_equal(widened.albedo, quantized(f.albedo)));
  // float_rgba_of: the packed frame's colour widened on a copy (the frame itself untouched), and a
  // frame that already has float colour given back as itself.
  std::optional<Frame> storage;
  const Frame& colour = float_rgba_of(packed, storage);
  ASSERT_TRUE(storage.has_value());
  EXPECT_EQ(&colour, &*storage);
  EXPECT_EQ(colour.width, f.width);
  EXPECT_EQ(colour.height, f.height);
  EXPECT_TRUE(bits_equal(colour.rgba, quantized(f.rgba)));
  EXPECT_EQ(packed.rgba_half.size(), f.rgba.size());
  std::optional<Frame> unused;
  EXPECT_EQ(&float_rgba_of(f, unused), &f);
  EXPECT_FALSE(unused.has_value());
}

// compare_frames in the half tier: a packed frame against float colour passes with a pixel one half
// ulp off and fails at two; one ulp on every pixel fails the normalised error; alpha stays exact.
TEST(FrameCompare, HalfTierAllowsOneHalfUlp) {
  Frame ref;
  ref.width = 32;
  ref.height = 32;
  const std::size_t n = ref.pixel_count();
  ref.rgba.assign(4 * n, 1.0f);
  auto packed_with = [&](int ulps, std::size_t from, std::size_t count) {
    Frame p = ref;
    p.rgba.clear();
    for (float v : ref.rgba) p.rgba_half.push_back(float_to_half(v));
    for (std::size_t i = from; i < from + count; ++i) p.rgba_half[i] = std::uint16_t(p.rgba_half[i] + ulps);
    return p;
  };
  EXPECT_TRUE(compare_frames(packed_with(0, 0, 0), ref).ok());
  EXPECT_TRUE(compare_frames(packed_with(1, 5, 1), ref).ok()) << compare_frames(packed_with(1, 5, 1), ref).report();
  EXPECT_FALSE(compare_frames(packed_with(2, 5, 1), ref).ok());
  EXPECT_FALSE(compare_frames(packed_with(1, 0, n), ref).ok()) << "every pixel one ulp off: normalised error 1e-3";
  EXPECT_FALSE(compare_frames(packed_with(-1, 3 * n, 1), ref).ok()) << "alpha must be exact";
}

TEST(ExrRoundTrip, OnlyRequestedChannels) {
  Frame f = make_frame(4, 4, 3);
  Outputs o;  // default: rgba, z, half, zip
  const auto info = inspect_exr(encode_exr({f}, o, false)).at(0);
  std::set<std::string> names;
  for (const auto& c : info.channels) names.insert(c.name);
  EXPECT_EQ(names, (std::set<std::string>{"A", "B", "G", "R", "Z"}));
  const Frame g = decode_exr(encode_exr({f}, o, false), {}).at(0);
  EXPECT_TRUE(g.normal.empty());
  EXPECT_TRUE(g.id.empty());
  EXPECT_EQ(g.z.size(), 16u);
}

TEST(ExrCompression, EveryName) {
  const std::set<std::string> lossless = {"none", "rle", "zips", "zip", "piz"};
  ASSERT_EQ(exr_compression_names().size(), 10u);
  for (const std::string& name : exr_compression_names()) {
    for (PixelType pt : {PixelType::half, PixelType::float32}) {
      SCOPED_TRACE(name + (pt == PixelType::half ? " half" : " float"));
      const Frame f = make_frame(37, 23, 4, /*noisy=*/!lossless.count(name) ? false : true);
      const auto bytes = encode_exr({f}, with(kAllFloat, pt, name), false);
      EXPECT_EQ(inspect_exr(bytes).at(0).compression, name);
      const Frame g = decode_exr(bytes, {}).at(0);
      EXPECT_EQ(g.id, f.id);  // UINT is lossless in every compression
      const auto want_rgba = pt == PixelType::half ? quantized(f.rgba) : f.rgba;
      if (lossless.count(name)) {
        EXPECT_TRUE(bits_equal(g.rgba, want_rgba));
        EXPECT_TRUE(bits_equal(g.z, f.z));
        EXPECT_TRUE(bits_equal(g.position, f.position));
      } else {  // lossy codecs: close on smooth content, +inf depth kept
        for (std::size_t i = 0; i < f.rgba.size(); ++i) ASSERT_NEAR(g.rgba[i], f.rgba[i], 0.02) << i;
        for (std::size_t i = 1; i < f.z.size(); ++i) ASSERT_NEAR(g.z[i], f.z[i], 1e-3 * f.z[i]) << i;
        EXPECT_TRUE(std::isinf(g.z[0]));
      }
    }
  }
}

TEST(ExrCompression, UnknownNameAndBadFrames) {
  const Frame f = make_frame(4, 3, 5);
  EXPECT_THROW(encode_exr({f}, with(kAllFloat, PixelType::half, "lzw"), false), std::invalid_argument);
  EXPECT_NO_THROW(encode_exr({f}, with(kAllFloat, PixelType::half, "PIZ"), false));  // names are case-insensitive
  Frame bad = f;
  bad.normal.pop_back();
  try {
    encode_exr({bad}, kAllFloat, false);
    ADD_FAILURE() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("\"n\""), std::string::npos) << e.what();
  }
  EXPECT_THROW(encode_exr({f, f}, kAllFloat, false), std::invalid_argument);  // single-part holds one frame
  EXPECT_THROW(encode_exr({}, kAllFloat, true), std::invalid_argument);
  EXPECT_THROW(encode_exr({f, make_frame(5, 3, 6)}, kAllFloat, true), std::invalid_argument);
}

TEST(ExrMultiPart, BatchPartNamesAndContents) {
  std::vector<Frame> frames;
  for (unsigned i = 0; i < 3; ++i) {
    frames.push_back(make_frame(6, 4, 10 + i));
    frames.back().attributes["camera"] = std::to_string(i);
  }
  const auto bytes = encode_exr(frames, kAllFloat, true);
  const auto info = inspect_exr(bytes);
  ASSERT_EQ(info.size(), 3u);
  EXPECT_EQ(info[0].name, "frame0000");
  EXPECT_EQ(info[1].name, "frame0001");
  EXPECT_EQ(info[2].name, "frame0002");
  const auto back = decode_exr(bytes, {});
  ASSERT_EQ(back.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(bits_equal(back[i].rgba, frames[i].rgba)) << i;
    EXPECT_EQ(back[i].id, frames[i].id) << i;
    EXPECT_EQ(back[i].attributes.at("camera"), std::to_string(i));
  }
  // One frame as a batch is still multi-part with a part name; single-part has none.
  EXPECT_EQ(inspect_exr(encode_exr({frames[0]}, kAllFloat, true)).at(0).name, "frame0000");
  EXPECT_EQ(inspect_exr(encode_exr({frames[0]}, kAllFloat, false)).at(0).name, "");
}

// ExrBatchWriter (the pipeline's writer) makes the bytes encode_exr makes of the same frames, for
// every compression, both colour types, a packed-half frame, frames added out of order, a batch
// and a single part, as bytes, as a file and as a payload string; and it keeps frames only where
// the compression is not ours.
TEST(ExrBatchWriter, SameBytesAsEncodeExr) {
  for (const std::string& name : exr_compression_names()) {
    for (PixelType pt : {PixelType::half, PixelType::float32}) {
      SCOPED_TRACE(name + (pt == PixelType::half ? " half" : " float"));
      const Outputs o = with(kAllFloat, pt, name);
      std::vector<Frame> frames;
      for (unsigned i = 0; i < 3; ++i) frames.push_back(make_frame(19, 37, 40 + i, name != "dwaa" && name != "dwab"));
      if (pt == PixelType::half) {  // frame 1 as the device packs it: binary16 colour planes only
        for (float v : frames[1].rgba) frames[1].rgba_half.push_back(Imath::half(v).bits());
        for (float v : frames[1].albedo) frames[1].albedo_half.push_back(Imath::half(v).bits());
        frames[1].rgba.clear();
        frames[1].albedo.clear();
      }
      const std::vector<std::uint8_t> want = encode_exr(frames, o, true);
      ExrBatchWriter w(o, true, frames.size());
      for (std::size_t i : {std::size_t(2), std::size_t(0), std::size_t(1)}) {
        Frame copy = frames[i];
        const Frame back = w.add(i, std::move(copy));
        if (w.keeps_frames()) EXPECT_EQ(back.width, 0);
        else EXPECT_TRUE(bits_equal(back.z, frames[i].z));  // handed back whole, for recycling
      }
      EXPECT_EQ(w.keeps_frames(), name != "zip" && name != "zips");
      EXPECT_TRUE(w.finish() == want);
      ExrBatchWriter to_file(o, true, frames.size());
      for (std::size_t i = 0; i < frames.size(); ++i) to_file.add(i, Frame(frames[i]));
      const std::string path = out_dir() + "/batch_writer.exr";
      std::ofstream(path, std::ios::binary | std::ios::trunc) << std::string(std::size_t(256) << 10, '\xA5');
      to_file.finish_to_file(path);  // over an older, longer file
      EXPECT_TRUE(file_bytes(path) == want);
      ExrBatchWriter single(o, false, 1);
      single.add(0, Frame(frames[0]));
      EXPECT_TRUE(single.finish() == encode_exr({frames[0]}, o, false));
      ExrBatchWriter as_text(o, true, frames.size());  // the same bytes as a reply payload
      for (std::size_t i = 0; i < frames.size(); ++i) as_text.add(i, Frame(frames[i]));
      EXPECT_TRUE(as_text.finish_text() == std::string(want.begin(), want.end()));
    }
  }
}

// Where a scanline file's first chunk (part 0, its first line) starts: its leader's offset.
std::uint64_t first_chunk_at(const std::string& path) {
  exr_context_t ctxt = nullptr;
  if (exr_start_read(&ctxt, path.c_str(), nullptr) != EXR_ERR_SUCCESS) return 0;
  exr_chunk_info_t info{};
  int multipart = 0;
  exr_get_count(ctxt, &multipart);
  const bool ok = exr_read_scanline_chunk_info(ctxt, 0, 0, &info) == EXR_ERR_SUCCESS;
  exr_finish(&ctxt);
  return ok ? info.data_offset - (multipart > 1 ? 12 : 8) : 0;
}

// write_as_added (the CLI's batch file): each frame's chunks go into the file as it is added, and
// the file is still the bytes encode_exr makes, for ZIP and ZIPS, half and float, frames added out
// of order; where a frame's header differs in size from frame 0's (the offsets predicted from frame
// 0 do not hold) the file is still right; a writer destroyed before finishing leaves no file; a path
// that cannot be created is refused up front, naming it; a device (/dev/null) is written at the end.
// The file is written over an older, longer one in place (not truncated first): no byte of it stays.
TEST(ExrBatchWriter, WriteAsAddedSameBytes) {
  auto older_file = [](const std::string& path) {  // 256 KiB of 0xA5, longer than any file below
    std::ofstream(path, std::ios::binary | std::ios::trunc) << std::string(std::size_t(256) << 10, '\xA5');
  };
  for (const char* name : {"zip", "zips"})
    for (PixelType pt : {PixelType::half, PixelType::float32}) {
      SCOPED_TRACE(std::string(name) + (pt == PixelType::half ? " half" : " float"));
      const Outputs o = with(kAllFloat, pt, name);
      std::vector<Frame> frames;
      for (unsigned i = 0; i < 4; ++i) frames.push_back(make_frame(23, 35, 60 + i, i % 2 == 0));
      const std::string path = out_dir() + "/write_as_added.exr";
      older_file(path);
      {
        ExrBatchWriter w(o, true, frames.size());
        w.write_as_added(path);
        for (std::size_t i : {std::size_t(2), std::size_t(0), std::size_t(1)}) w.add(i, Frame(frames[i]));
        EXPECT_EQ(w.parts_written_early(), 3u);  // 0, 1 and 2 once 1 came; 3 not yet added
        w.add(3, Frame(frames[3]));
        EXPECT_EQ(w.parts_written_early(), 4u);
        w.finish_to_file(path);
        // Left for the end: the headers and offset tables only, all that comes before the first chunk.
        EXPECT_EQ(w.bytes_written_by_finish(), first_chunk_at(path));
      }
      EXPECT_TRUE(file_bytes(path) == encode_exr(frames, o, true));

      std::vector<Frame> uneven = frames;  // frame 2's header is longer: the prediction stops there
      uneven[2].attributes["device"] = "a device with a much longer name";
      older_file(path);
      {
        ExrBatchWriter w(o, true, uneven.size());
        w.write_as_added(path);
        for (std::size_t i = 0; i < uneven.size(); ++i) w.add(i, Frame(uneven[i]));
        EXPECT_EQ(w.parts_written_early(), 2u);
        w.finish_to_file(path);
        EXPECT_EQ(w.bytes_written_by_finish(), file_bytes(path).size());  // every offset moved: all rewritten
      }
      EXPECT_TRUE(file_bytes(path) == encode_exr(uneven, o, true));

      {
        ExrBatchWriter abandoned(o, true, frames.size());
        abandoned.write_as_added(path);
        abandoned.add(0, Frame(frames[0]));
      }
      EXPECT_FALSE(std::filesystem::exists(path));
    }
  ExrBatchWriter bad(kAllFloat, true, 2);
  try {
    bad.write_as_added("/nonexistent-dir/x.exr");
    ADD_FAILURE() << "expected runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/x.exr"), std::string::npos) << e.what();
  }
  ExrBatchWriter device(kAllFloat, true, 2);
  device.write_as_added("/dev/null");
  device.add(0, make_frame(5, 4, 1));
  device.add(1, make_frame(5, 4, 2));
  EXPECT_EQ(device.parts_written_early(), 0u);
  device.finish_to_file("/dev/null");
  EXPECT_TRUE(std::filesystem::exists("/dev/null"));
}

// A job's result (assemble_exr_files): the frames' single-part files, chunks copied as they are
// stored, decode to the very frames the multi-part encode_exr of them holds, every plane bit for
// bit, for every compression; ZIP/ZIPS (OpenEXRCore writes both) are even the same bytes. The file
// passes OpenEXR's own checker (checkOpenEXRFile, what exrcheck runs, with its Core checks on but
// for DWA).
void expect_same_frames(const std::vector<Frame>& a, const std::vector<Frame>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    SCOPED_TRACE("frame " + std::to_string(i));
    EXPECT_EQ(a[i].width, b[i].width);
    EXPECT_EQ(a[i].height, b[i].height);
    EXPECT_TRUE(bits_equal(a[i].rgba, b[i].rgba));
    EXPECT_TRUE(bits_equal(a[i].z, b[i].z));
    EXPECT_TRUE(bits_equal(a[i].normal, b[i].normal));
    EXPECT_TRUE(bits_equal(a[i].position, b[i].position));
    EXPECT_TRUE(bits_equal(a[i].albedo, b[i].albedo));
    EXPECT_EQ(a[i].id, b[i].id);
    EXPECT_EQ(a[i].attributes, b[i].attributes);
    EXPECT_TRUE(a[i].world_to_camera == b[i].world_to_camera);
    EXPECT_TRUE(a[i].world_to_ndc == b[i].world_to_ndc);
  }
}

TEST(ExrAssemble, CopiedChunksDecodeToTheFramesForEveryCompression) {
  const std::string dir = out_dir() + "/assemble_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  for (const std::string& name : exr_compression_names()) {
    for (PixelType pt : {PixelType::half, PixelType::float32}) {
      SCOPED_TRACE(name + (pt == PixelType::half ? " half" : " float"));
      const Outputs o = with(kAllFloat, pt, name);
      std::vector<Frame> frames;
      std::vector<std::string> files;
      for (unsigned i = 0; i < 3; ++i) {
        // 37 lines: ZIP's last chunk is short; lossy DWA gets smooth planes
        frames.push_back(make_frame(23, 37, 70 + i, name != "dwaa" && name != "dwab"));
        frames.back().attributes["rig"] = "rig " + std::to_string(i);
        files.push_back(dir + "/" + name + std::to_string(int(pt)) + "_" + std::to_string(i) + ".exr");
        write_exr_bytes(files.back(), encode_exr({frames.back()}, o, false));
      }
      const std::vector<std::uint8_t> bytes = assemble_exr_files(files, o);
      const std::vector<std::uint8_t> want = encode_exr(frames, o, true);
      expect_same_frames(decode_exr(bytes, {}), decode_exr(want, {}));
      if (name == "zip" || name == "zips") {
        EXPECT_TRUE(bytes == want);
        // The checker has teeth: the same file cut short is a problem.
        EXPECT_TRUE(Imf::checkOpenEXRFile(reinterpret_cast<const char*>(bytes.data()), bytes.size() - 100, false,
                                          false, true));
      }
      const auto info = inspect_exr(bytes);
      ASSERT_EQ(info.size(), 3u);
      EXPECT_EQ(info[2].name, "frame0002");
      EXPECT_EQ(info[1].compression, name);
      // true means "a read threw". OpenEXR 3.1.5's Core check throws on every DWA file, also a
      // one-channel one its own C++ writer made, so DWA is checked through the C++ paths only.
      const bool core = name != "dwaa" && name != "dwab";
      EXPECT_FALSE(Imf::checkOpenEXRFile(reinterpret_cast<const char*>(bytes.data()), bytes.size(), false, false, core));
    }
  }
}

TEST(ExrAssemble, RefusesFilesThatAreNotOneFrameOfTheJob) {
  const std::string dir = out_dir() + "/assemble_bad_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  const Frame f = make_frame(8, 5, 3);
  const std::string zip = dir + "/zip.exr", piz = dir + "/piz.exr", two = dir + "/two.exr", big = dir + "/big.exr";
  write_exr_bytes(zip, encode_exr({f}, kAllFloat, false));
  write_exr_bytes(piz, encode_exr({f}, with(kAllFloat, PixelType::float32, "piz"), false));
  write_exr_bytes(two, encode_exr({f, f}, kAllFloat, true));
  write_exr_bytes(big, encode_exr({make_frame(9, 5, 4)}, kAllFloat, false));
  auto expect_refused = [&](const std::vector<std::string>& files, const std::string& needle) {
    try {
      assemble_exr_files(files, kAllFloat);
      ADD_FAILURE() << "expected an error containing \"" << needle << "\"";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_refused({zip, piz}, piz + ": compression piz, the job's is zip");
  expect_refused({zip, two}, two + ": 2 parts, not 1");
  expect_refused({zip, big}, big + ": its size differs");
  expect_refused({zip, dir + "/missing.exr"}, dir + "/missing.exr");
  EXPECT_THROW(assemble_exr_files({}, kAllFloat), std::invalid_argument);
}

TEST(ExrBatchWriter, RefusesWhatEncodeExrRefuses) {
  const Frame f = make_frame(4, 3, 5);
  EXPECT_THROW(ExrBatchWriter(with(kAllFloat, PixelType::half, "lzw"), true, 2), std::invalid_argument);
  EXPECT_THROW(ExrBatchWriter(kAllFloat, false, 2), std::invalid_argument);  // single part: one frame
  EXPECT_THROW(ExrBatchWriter(kAllFloat, true, 0), std::invalid_argument);
  ExrEncodeOptions bad_level;
  bad_level.zip_level = 13;
  EXPECT_THROW(ExrBatchWriter(kAllFloat, true, 1, bad_level), std::invalid_argument);
  ExrBatchWriter w(kAllFloat, true, 2);
  EXPECT_THROW(w.add(2, Frame(f)), std::invalid_argument);  // no such part
  Frame bad = f;
  bad.normal.pop_back();
  EXPECT_THROW(w.add(0, std::move(bad)), std::invalid_argument);
  w.add(0, Frame(f));
  EXPECT_THROW(w.add(0, Frame(f)), std::invalid_argument);              // twice
  EXPECT_THROW(w.add(1, make_frame(5, 3, 6)), std::invalid_argument);  // another size
  EXPECT_THROW(w.finish(), std::invalid_argument);                      // frame 1 never added
  ExrBatchWriter one(kAllFloat, false, 1);
  one.add(0, Frame(f));
  try {
    one.finish_to_file("/nonexistent-dir/x.exr");
    ADD_FAILURE() << "expected runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/x.exr"), std::string::npos) << e.what();
  }
}

TEST(ExrHeader, AttributesAndMatrices) {
  const Frame f = make_frame(5, 5, 20);
  const auto bytes = encode_exr({f}, kAllFloat, true);
  const auto info = inspect_exr(bytes).at(0);
  const auto& a = info.string_attributes;
  EXPECT_EQ(a.at("clshade/depth"), "eye_z (positive distance along -z of the eye)");
  EXPECT_EQ(a.at("clshade/normal"), "world");
  EXPECT_EQ(a.at("clshade/position"), "world");
  EXPECT_EQ(a.at("clshade/backend"), "reference");
  EXPECT_EQ(a.at("clshade/device"), "cpu (test)");
  EXPECT_TRUE(info.has_world_to_camera);
  EXPECT_TRUE(info.has_world_to_ndc);
  const Frame g = decode_exr(bytes, {}).at(0);
  EXPECT_EQ(g.world_to_camera, f.world_to_camera);
  EXPECT_EQ(g.world_to_ndc, f.world_to_ndc);

  // The stored matrices follow OpenEXR's row-vector convention: p_cam = p_world * M.
  Imf::StdISStream is;
  is.str(std::string(bytes.begin(), bytes.end()));
  Imf::MultiPartInputFile file(is);
  const Imath::M44f m = Imf::worldToCamera(file.header(0));
  const Imath::V3f pw(0.3f, -1.2f, 2.0f);
  Imath::V3f pc;
  m.multVecMatrix(pw, pc);
  const glm::vec4 want = f.world_to_camera * glm::vec4(0.3f, -1.2f, 2.0f, 1.0f);
  EXPECT_NEAR(pc.x, want.x, 1e-5);
  EXPECT_NEAR(pc.y, want.y, 1e-5);
  EXPECT_NEAR(pc.z, want.z, 1e-5);
  // The eye (1, 2, 5) maps to the camera origin.
  m.multVecMatrix(Imath::V3f(1, 2, 5), pc);
  EXPECT_NEAR(pc.length(), 0.0f, 1e-5);
}

TEST(ExrFile, WriteReadAndErrors) {
  const Frame f = make_frame(8, 8, 30);
  const std::string path = out_dir() + "/roundtrip.exr";
  write_exr_file(path, {f}, kAllFloat, false);
  const auto back = read_exr_file(path, {});
  ASSERT_EQ(back.size(), 1u);
  EXPECT_TRUE(bits_equal(back[0].position, f.position));
  try {
    read_exr_file(out_dir() + "/does-not-exist.exr", {});
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("does-not-exist.exr"), std::string::npos) << e.what();
  }
  EXPECT_THROW(write_exr_file(out_dir() + "/no/such/dir/x.exr", {f}, kAllFloat, false), std::runtime_error);
}

TEST(ExrThreads, EncodeWithThreadPool) {
  set_exr_threads(2);
  const Frame f = make_frame(64, 64, 31);
  EXPECT_TRUE(bits_equal(decode_exr(encode_exr({f}, kAllFloat, false), {}).at(0).rgba, f.rgba));
  set_exr_threads(0);
  EXPECT_THROW(set_exr_threads(-1), std::invalid_argument);
}

// ---- Untrusted policy ------------------------------------------------------------------------

TEST(ExrUntrusted, AcceptsOwnScanlineOutput) {
  Frame f = make_frame(6, 6, 40);
  for (const std::string comp : {"none", "rle", "zips", "zip"}) {
    const auto back = decode_exr(encode_exr({f}, with(kAllFloat, PixelType::half, comp), false), untrusted());
    EXPECT_EQ(back.at(0).id, f.id) << comp;
  }
}

TEST(ExrUntrusted, RejectsPizAndOtherCodecs) {
  const Frame f = make_frame(6, 6, 41);
  expect_read_error(encode_exr({f}, with(kAllFloat, PixelType::half, "piz"), false), untrusted(), "\"piz\"");
  expect_read_error(encode_exr({f}, with(kAllFloat, PixelType::half, "dwaa"), false), untrusted(), "\"dwaa\"");
  EXPECT_NO_THROW(decode_exr(encode_exr({f}, with(kAllFloat, PixelType::half, "piz"), false), {}));  // trusted ok
}

TEST(ExrUntrusted, RejectsMultiPart) {
  const Frame f = make_frame(4, 4, 42);
  expect_read_error(encode_exr({f, f}, kAllFloat, true), untrusted(), "multi-part");
}

TEST(ExrUntrusted, RejectsOversizeDataWindow) {
  const Frame f = make_frame(64, 40, 43);
  const auto bytes = encode_exr({f}, kAllFloat, false);
  ExrReadPolicy p = untrusted();
  p.max_width = 32;
  expect_read_error(bytes, p, "");
  ExrReadPolicy trusted;
  trusted.max_height = 39;
  expect_read_error(bytes, trusted, "");
  // A header that claims 100000 x 100000 pixels (no pixel data): rejected before anything is allocated.
  Imf::Header h(100000, 100000);
  h.channels().insert("R", Imf::Channel(Imf::FLOAT));
  Imf::StdOSStream os;
  { Imf::OutputFile file(os, h); }
  expect_read_error(to_bytes(os.str()), untrusted(), "");
  expect_read_error(to_bytes(os.str()), {}, "");
}

TEST(ExrUntrusted, RejectsNanAndInf) {
  Frame f = make_frame(5, 5, 44);
  f.rgba[7] = std::numeric_limits<float>::quiet_NaN();
  const auto nan_bytes = encode_exr({f}, kAllFloat, false);
  expect_read_error(nan_bytes, untrusted(), "NaN");
  EXPECT_TRUE(std::isnan(decode_exr(nan_bytes, {}).at(0).rgba[7]));  // trusted reads it as is
  f = make_frame(5, 5, 44);
  f.position[3] = -std::numeric_limits<float>::infinity();
  expect_read_error(encode_exr({f}, kAllFloat, false), untrusted(), "infinite");
  // +inf depth is the contract's "empty" and accepted unless the policy says otherwise.
  f = make_frame(5, 5, 44);
  const auto inf_z = encode_exr({f}, kAllFloat, false);
  EXPECT_NO_THROW(decode_exr(inf_z, untrusted()));
  ExrReadPolicy strict = untrusted();
  strict.allow_infinite_depth = false;
  expect_read_error(inf_z, strict, "infinite");
}

// Writes a file with OpenEXR directly: one channel of the given name/type, scanline or tiled.
std::vector<std::uint8_t> craft(const std::string& channel, Imf::PixelType type, bool tiled,
                                Imf::Compression comp = Imf::ZIP_COMPRESSION) {
  const int w = 20, h = 10;
  Imf::Header header(w, h);
  header.compression() = comp;
  header.channels().insert(channel, Imf::Channel(type));
  std::vector<float> fv(std::size_t(w * h), 0.5f);
  std::vector<std::uint32_t> uv(std::size_t(w * h), 7u);
  std::vector<Imath::half> hv(std::size_t(w * h), Imath::half(0.5f));
  char* base = type == Imf::FLOAT  ? reinterpret_cast<char*>(fv.data())
               : type == Imf::UINT ? reinterpret_cast<char*>(uv.data())
                                   : reinterpret_cast<char*>(hv.data());
  const std::size_t stride = type == Imf::HALF ? 2 : 4;
  Imf::FrameBuffer fb;
  fb.insert(channel, Imf::Slice(type, base, stride, stride * w));
  Imf::StdOSStream os;
  if (tiled) {
    header.setTileDescription(Imf::TileDescription(8, 8, Imf::ONE_LEVEL));
    Imf::TiledOutputFile file(os, header);
    file.setFrameBuffer(fb);
    file.writeTiles(0, file.numXTiles() - 1, 0, file.numYTiles() - 1);
  } else {
    Imf::OutputFile file(os, header);
    file.setFrameBuffer(fb);
    file.writePixels(h);
  }
  return to_bytes(os.str());
}

TEST(ExrUntrusted, TiledAcceptedChannelsChecked) {
  const auto tiled = craft("Z", Imf::FLOAT, true);
  const Frame f = decode_exr(tiled, untrusted()).at(0);
  EXPECT_EQ(f.width, 20);
  EXPECT_EQ(f.height, 10);
  ASSERT_EQ(f.z.size(), 200u);
  EXPECT_EQ(f.z[199], 0.5f);
  EXPECT_EQ(decode_exr(craft("id", Imf::UINT, true), untrusted()).at(0).id[5], 7u);
  expect_read_error(craft("Z", Imf::HALF, false), untrusted(), "\"Z\" has type half");
  expect_read_error(craft("id", Imf::FLOAT, false), untrusted(), "\"id\" has type float");
  expect_read_error(craft("foo", Imf::FLOAT, false), untrusted(), "unexpected channel \"foo\"");
  expect_read_error(craft("R", Imf::HALF, false), untrusted(), "missing from group \"rgba\"");
  expect_read_error(craft("Z", Imf::FLOAT, true, Imf::PIZ_COMPRESSION), untrusted(), "\"piz\"");
  // Trusted: missing colour channels are filled (A = 1), unknown channels ignored.
  const Frame r = decode_exr(craft("R", Imf::HALF, false), {}).at(0);
  ASSERT_EQ(r.rgba.size(), 800u);
  EXPECT_EQ(r.rgba[0], 0.5f);
  EXPECT_EQ(r.rgba[200], 0.0f);
  EXPECT_EQ(r.rgba[600], 1.0f);
  EXPECT_TRUE(decode_exr(craft("foo", Imf::FLOAT, false), {}).at(0).rgba.empty());
}

TEST(ExrUntrusted, HeaderAttributeSizesChecked) {
  // An attribute that claims 2 GiB in a tiny file: rejected before OpenEXR allocates it.
  Frame f = make_frame(4, 4, 60);
  auto bytes = encode_exr({f}, kAllFloat, false);
  const std::string key("clshade/normal\0string\0", 22);
  const std::string text(bytes.begin(), bytes.end());
  const std::size_t at = text.find(key);
  ASSERT_NE(at, std::string::npos);
  const std::int32_t huge = 0x7ffffff0;
  std::memcpy(&bytes[at + key.size()], &huge, 4);
  expect_read_error(bytes, {}, "\"clshade/normal\": size 2147483632 exceeds the file");
  expect_read_error(bytes, untrusted(), "exceeds the file");
  EXPECT_THROW(inspect_exr(bytes), std::runtime_error);
  // A preview image attribute (a type that allocates from its own fields) only in trusted mode.
  Imf::Header h(8, 8);
  h.channels().insert("Z", Imf::Channel(Imf::FLOAT));
  h.setPreviewImage(Imf::PreviewImage(4, 4));
  std::vector<float> z(64, 1.0f);
  Imf::FrameBuffer fb;
  fb.insert("Z", Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(z.data()), 4, 32));
  Imf::StdOSStream os;
  {
    Imf::OutputFile file(os, h);
    file.setFrameBuffer(fb);
    file.writePixels(8);
  }
  expect_read_error(to_bytes(os.str()), untrusted(), "attribute type \"preview\" is not accepted");
  EXPECT_EQ(decode_exr(to_bytes(os.str()), {}).at(0).z.at(63), 1.0f);
}

TEST(ExrUntrusted, GarbageBytes) {
  std::mt19937 rng(45);
  for (std::size_t size : {0u, 3u, 8u, 100u, 5000u}) {
    std::vector<std::uint8_t> bytes(size);
    for (auto& b : bytes) b = std::uint8_t(rng());
    EXPECT_THROW(decode_exr(bytes, untrusted()), std::runtime_error) << size;
    EXPECT_THROW(decode_exr(bytes, {}), std::runtime_error) << size;
    if (size >= 4) {  // with the right magic number and version
      bytes[0] = 0x76, bytes[1] = 0x2f, bytes[2] = 0x31, bytes[3] = 0x01;
      EXPECT_THROW(decode_exr(bytes, untrusted()), std::runtime_error) << size;
    }
  }
  expect_read_error({1, 2, 3, 4, 5, 6, 7, 8, 9}, {}, "magic");
}

TEST(ExrUntrusted, TruncatedFilesNeverCrash) {
  const Frame f = make_frame(16, 12, 46);
  for (const std::string comp : {"none", "zip", "rle"}) {
    const auto bytes = encode_exr({f}, with(kAllFloat, PixelType::half, comp), false);
    for (std::size_t len = 0; len < bytes.size(); len += (len < 400 ? 1 : 37)) {
      const std::vector<std::uint8_t> cut(bytes.begin(), bytes.begin() + std::ptrdiff_t(len));
      EXPECT_THROW(decode_exr(cut, untrusted()), std::runtime_error) << comp << " length " << len;
    }
  }
  // Truncated multi-part batch, trusted policy.
  const auto batch = encode_exr({f, f}, kAllFloat, true);
  for (std::size_t len = 0; len < batch.size(); len += 53) {
    const std::vector<std::uint8_t> cut(batch.begin(), batch.begin() + std::ptrdiff_t(len));
    EXPECT_THROW(decode_exr(cut, {}), std::runtime_error) << "length " << len;
  }
}

TEST(ExrUntrusted, CorruptedBytesNeverCrash) {
  const Frame f = make_frame(16, 12, 47);
  const auto bytes = encode_exr({f}, with(kAllFloat, PixelType::half, "zip"), false);
  std::mt19937 rng(48);
  int failures = 0;
  for (int trial = 0; trial < 300; ++trial) {
    auto bad = bytes;
    const int flips = 1 + int(rng() % 4);
    for (int k = 0; k < flips; ++k) bad[rng() % bad.size()] ^= std::uint8_t(1u << (rng() % 8));
    try {
      decode_exr(bad, untrusted());  // may succeed (a flip in pixel data of an uncompressed run)
    } catch (const std::runtime_error&) {
      ++failures;
    }
  }
  EXPECT_GT(failures, 0);
}

// ---- OpenEXR's own tools ---------------------------------------------------------------------

bool on_path(const std::string& tool) {
  const char* path = std::getenv("PATH");
  if (!path) return false;
  std::string p = path;
  std::size_t start = 0;
  while (start <= p.size()) {
    const std::size_t end = std::min(p.find(':', start), p.size());
    if (std::filesystem::exists(std::filesystem::path(p.substr(start, end - start)) / tool)) return true;
    start = end + 1;
  }
  return false;
}

std::string run(const std::string& cmd) {
  std::string out;
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) return out;
  std::array<char, 4096> buf;
  std::size_t got;
  while ((got = std::fread(buf.data(), 1, buf.size(), pipe)) > 0) out.append(buf.data(), got);
  pclose(pipe);
  return out;
}

TEST(ExrTools, ExrheaderReadsBatch) {
  if (!on_path("exrheader")) GTEST_SKIP() << "exrheader not on PATH (Debian package openexr)";
  const std::string path = out_dir() + "/batch.exr";
  write_exr_file(path, {make_frame(8, 6, 50), make_frame(8, 6, 51)}, with(kAllFloat, PixelType::half, "piz"), true);
  const std::string out = run("exrheader '" + path + "' 2>&1");
  EXPECT_NE(out.find("frame0000"), std::string::npos) << out;
  EXPECT_NE(out.find("frame0001"), std::string::npos) << out;
  EXPECT_NE(out.find("worldToCamera"), std::string::npos) << out;
  EXPECT_NE(out.find("worldToNDC"), std::string::npos) << out;
  EXPECT_NE(out.find("clshade/depth"), std::string::npos) << out;
  EXPECT_NE(out.find("piz"), std::string::npos) << out;
  EXPECT_NE(out.find("albedo.R"), std::string::npos) << out;
  EXPECT_EQ(out.find("cannot"), std::string::npos) << out;
}

TEST(ExrTools, ExrinfoReadsBatch) {
  if (!on_path("exrinfo")) GTEST_SKIP() << "exrinfo not on PATH (Debian package openexr)";
  const std::string path = out_dir() + "/batch_info.exr";
  write_exr_file(path, {make_frame(8, 6, 52), make_frame(8, 6, 53)}, kAllFloat, true);
  const std::string out = run("exrinfo -v '" + path + "' 2>&1");
  EXPECT_NE(out.find("frame0001"), std::string::npos) << out;
  EXPECT_NE(out.find("'id': uint"), std::string::npos) << out;
  EXPECT_NE(out.find("'Z': float"), std::string::npos) << out;
  EXPECT_NE(out.find("'R': float"), std::string::npos) << out;  // pixel_type float
}

}  // namespace
}  // namespace clshade
