// Tests of render/image/exr_zip.h and of encode_exr's ZIP/ZIPS path through it: the chunk layout
// against hand-packed bytes, the spec's transform undone independently (zlib + the inverse
// predictor and interleave written here), decode == frame bit for bit for every channel type,
// compression, size and thread count, the same decoded frames and header as OpenEXR's own writer,
// and the file size against OpenEXR's writer.
#include "render/image/exr_zip.h"
#include "render/image/deflate_writer.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <tuple>

#include "render/image/exr.h"
#include "render/image/half.h"

namespace clshade {
namespace {

const Outputs kAll{{OutputChannel::rgba, OutputChannel::z, OutputChannel::n, OutputChannel::p, OutputChannel::albedo,
                    OutputChannel::id},
                   PixelType::float32,
                   "zip"};

Outputs with(Outputs o, PixelType pt, const std::string& compression) {
  o.pixel_type = pt;
  o.compression = compression;
  return o;
}

// Every plane filled; `noisy`: random values (incompressible), else a shaded disc on an empty
// background, like a render (compressible).
Frame make_frame(int w, int h, unsigned seed, bool noisy) {
  Frame f;
  f.width = w;
  f.height = h;
  const std::size_t n = f.pixel_count();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-4.0f, 4.0f);
  f.rgba.assign(4 * n, 0.0f);
  f.z.assign(n, std::numeric_limits<float>::infinity());
  f.normal.assign(3 * n, 0.0f);
  f.position.assign(3 * n, 0.0f);
  f.albedo.assign(3 * n, 0.0f);
  f.id.assign(n, kEmptyId);
  const float cx = 0.5f * float(w), cy = 0.5f * float(h), r = 0.45f * float(std::min(w, h)) + 0.5f;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(w) + std::size_t(x);
      const float dx = (float(x) + 0.5f - cx) / r, dy = (float(y) + 0.5f - cy) / r;
      const bool inside = noisy || dx * dx + dy * dy < 1.0f;
      if (!inside) continue;
      const float nz = noisy ? u(rng) : std::sqrt(std::max(0.0f, 1.0f - dx * dx - dy * dy));
      for (int c = 0; c < 4; ++c) f.rgba[std::size_t(c) * n + i] = noisy ? u(rng) : 0.1f * float(c + 1) * nz;
      f.z[i] = noisy ? std::abs(u(rng)) + 0.5f : 5.0f - nz;
      for (int c = 0; c < 3; ++c) {
        f.normal[std::size_t(c) * n + i] = noisy ? u(rng) : (c == 0 ? dx : c == 1 ? dy : nz);
        f.position[std::size_t(c) * n + i] = noisy ? u(rng) : float(c) + dx;
        f.albedo[std::size_t(c) * n + i] = noisy ? u(rng) : 0.2f * float(c + 1);
      }
      f.id[i] = noisy ? std::uint32_t(rng()) : 7u;
    }
  f.rgba[0] = -0.0f;
  if (n > 1) f.id[n - 1] = 0xFFFFFFFEu;
  f.world_to_camera[3][0] = 1.5f;
  f.world_to_ndc[1][2] = -2.25f;
  f.attributes = {{"backend", "test"}, {"a-rather-long-attribute-name-over-31-chars", "long"}};
  return f;
}

std::vector<float> as_half(const std::vector<float>& v) {
  std::vector<float> q(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) q[i] = half_to_float(float_to_half(v[i]));
  return q;
}

template <class T>
::testing::AssertionResult bits_equal(const std::vector<T>& got, const std::vector<T>& want, const char* what) {
  if (got.size() != want.size())
    return ::testing::AssertionFailure() << what << ": " << got.size() << " values, expected " << want.size();
  for (std::size_t i = 0; i < got.size(); ++i)
    if (std::memcmp(&got[i], &want[i], sizeof(T)) != 0)
      return ::testing::AssertionFailure() << what << ": first difference at value " << i;
  return ::testing::AssertionSuccess();
}

// The frame as a file of pixel type `pt` must decode: float channels exact, half ones the rounded floats.
void expect_decodes_to(const std::vector<std::uint8_t>& bytes, const Frame& f, PixelType pt, const std::string& ctx) {
  SCOPED_TRACE(ctx);
  const std::vector<Frame> back = decode_exr(bytes, {});
  ASSERT_EQ(back.size(), 1u);
  const Frame& g = back[0];
  ASSERT_EQ(g.width, f.width);
  ASSERT_EQ(g.height, f.height);
  const bool half = pt == PixelType::half;
  EXPECT_TRUE(bits_equal(g.rgba, half ? as_half(f.rgba) : f.rgba, "rgba"));
  EXPECT_TRUE(bits_equal(g.albedo, half ? as_half(f.albedo) : f.albedo, "albedo"));
  EXPECT_TRUE(bits_equal(g.z, f.z, "z"));
  EXPECT_TRUE(bits_equal(g.normal, f.normal, "n"));
  EXPECT_TRUE(bits_equal(g.position, f.position, "p"));
  EXPECT_TRUE(bits_equal(g.id, f.id, "id"));
  EXPECT_EQ(g.world_to_camera, f.world_to_camera);
  EXPECT_EQ(g.world_to_ndc, f.world_to_ndc);
}

ExrEncodeOptions openexr_writer() {
  ExrEncodeOptions o;
  o.openexr_zip = true;
  return o;
}

struct ThreadsGuard {
  ~ThreadsGuard() { set_exr_threads(0); }
};

// ---- Chunk layout and transform --------------------------------------------------------------

TEST(ExrZipChunks, PackedBytesAreTheFileLayout) {
  // 2x3 part: a half channel from floats, a binary16 channel, a float and a uint channel.
  const std::vector<float> hf = {1.0f, -2.0f, 0.5f, 0.0f, 65504.0f, -0.0f};
  const std::vector<std::uint16_t> hb = {0x1234, 0xabcd, 0, 1, 2, 3};
  const std::vector<float> fl = {1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f};
  const std::vector<std::uint32_t> ui = {0x01020304u, 0xa0b0c0d0u, 0, 0, 0, 0xffffffffu};
  exr_zip::PartSource part;
  part.width = 2;
  part.height = 3;
  part.channels = {{exr_zip::Sample::half_from_float, hf.data()},
                   {exr_zip::Sample::half_bits, hb.data()},
                   {exr_zip::Sample::float_bits, fl.data()},
                   {exr_zip::Sample::uint_bits, ui.data()}};
  // Line 0 by hand: half 1.0 = 0x3c00, -2.0 = 0xc000; 0x1234, 0xabcd; float 1.0 = 0x3f800000,
  // 2.0 = 0x40000000; the uints; each little-endian.
  const std::vector<std::uint8_t> line0 = {0x00, 0x3c, 0x00, 0xc0, 0x34, 0x12, 0xcd, 0xab, 0x00, 0x00, 0x80, 0x3f,
                                           0x00, 0x00, 0x00, 0x40, 0x04, 0x03, 0x02, 0x01, 0xd0, 0xc0, 0xb0, 0xa0};
  EXPECT_EQ(exr_zip::pack_chunk(part, 1, 0), line0);
  const std::vector<std::uint8_t> all = exr_zip::pack_chunk(part, 16, 0);  // one chunk, 3 lines
  ASSERT_EQ(all.size(), 3 * line0.size());
  EXPECT_TRUE(std::equal(line0.begin(), line0.end(), all.begin()));
  // Line 2: half 65504 = 0x7bff, -0.0 = 0x8000; 2, 3; 5.0 = 0x40a00000, 6.0 = 0x40c00000; 0, ~0.
  const std::vector<std::uint8_t> line2 = {0xff, 0x7b, 0x00, 0x80, 0x02, 0x00, 0x03, 0x00, 0x00, 0x00, 0xa0, 0x40,
                                           0x00, 0x00, 0xc0, 0x40, 0x00, 0x00, 0x00, 0x00, 0xff, 0xff, 0xff, 0xff};
  EXPECT_EQ(exr_zip::pack_chunk(part, 1, 2), line2);
  EXPECT_EQ(exr_zip::chunk_count(part, 16), 1);
  EXPECT_EQ(exr_zip::chunk_count(part, 1), 3);
}

// Undoes a chunk the way the spec describes a reader doing it, written here independently:
// zlib inflate, then p -> t (t[i] = p[i] + t[i-1] - 128), then interleave the halves back.
std::vector<std::uint8_t> undo_zip(const std::vector<std::uint8_t>& chunk, std::size_t raw_size) {
  if (chunk.size() == raw_size) return chunk;  // stored as is
  std::vector<std::uint8_t> p(raw_size);
  uLongf got = uLongf(raw_size);
  EXPECT_EQ(uncompress(p.data(), &got, chunk.data(), uLong(chunk.size())), Z_OK);
  EXPECT_EQ(got, uLongf(raw_size));
  for (std::size_t i = 1; i < p.size(); ++i) p[i] = std::uint8_t(p[i] + p[i - 1] - 128);
  std::vector<std::uint8_t> out(raw_size);
  const std::size_t half = (raw_size + 1) / 2;
  for (std::size_t i = 0; i < raw_size; ++i) out[i] = (i % 2 == 0) ? p[i / 2] : p[half + i / 2];
  return out;
}

TEST(ExrZipChunks, ZlibStreamUndoesToThePackedBytes) {
  const Frame f = make_frame(37, 35, 3, false);  // 35 lines: ZIP chunks 16, 16, 3
  exr_zip::PartSource part;
  part.width = f.width;
  part.height = f.height;
  part.channels = {{exr_zip::Sample::half_from_float, f.rgba.data()},
                   {exr_zip::Sample::float_bits, f.z.data()},
                   {exr_zip::Sample::uint_bits, f.id.data()}};
  for (const auto deflater : {exr_zip::Deflater::libdeflate, exr_zip::Deflater::isal, exr_zip::Deflater::halves,
                              exr_zip::Deflater::greedy, exr_zip::Deflater::greedy_halves}) {
   part.deflater = deflater;
   for (int lines : {exr_zip::kZipLines, exr_zip::kZipsLines}) {
    for (int threads : {1, 3}) {
      SCOPED_TRACE("deflater " + std::to_string(int(deflater)));
      const auto out = exr_zip::compress_parts({part, part}, lines, 4, threads);
      ASSERT_EQ(out.size(), 2u);
      for (const auto& chunks : out) {
        ASSERT_EQ(int(chunks.size()), exr_zip::chunk_count(part, lines));
        for (int c = 0; c < int(chunks.size()); ++c) {
          const std::vector<std::uint8_t> raw = exr_zip::pack_chunk(part, lines, c);
          EXPECT_LT(chunks[std::size_t(c)].size(), raw.size()) << "a smooth chunk compresses";
          EXPECT_EQ(undo_zip(chunks[std::size_t(c)], raw.size()), raw) << "lines " << lines << " chunk " << c;
        }
      }
    }
   }
  }
}

TEST(ExrZipChunks, IncompressibleChunksAreStoredAsPacked) {
  const Frame f = make_frame(19, 20, 4, true);
  exr_zip::PartSource part;
  part.width = f.width;
  part.height = f.height;
  part.channels = {{exr_zip::Sample::uint_bits, f.id.data()}};  // random 32-bit words
  for (const auto deflater : {exr_zip::Deflater::libdeflate, exr_zip::Deflater::isal, exr_zip::Deflater::halves,
                              exr_zip::Deflater::greedy, exr_zip::Deflater::greedy_halves}) {
    part.deflater = deflater;
    const auto out = exr_zip::compress_parts({part}, exr_zip::kZipLines, 6, 2);
    ASSERT_EQ(out.at(0).size(), 2u);
    for (int c = 0; c < 2; ++c) EXPECT_EQ(out[0][std::size_t(c)], exr_zip::pack_chunk(part, exr_zip::kZipLines, c));
  }
  EXPECT_THROW(exr_zip::compress_parts({part}, 32, 4, 1), std::invalid_argument);  // not ZIP's or ZIPS's
  EXPECT_THROW(exr_zip::compress_parts({part}, 16, 0, 1), std::invalid_argument);
  EXPECT_THROW(exr_zip::compress_parts({part}, 16, 13, 1), std::invalid_argument);
}

// zlib's own inflate of a stream that should hold exactly `want`.
::testing::AssertionResult inflates_to(const std::vector<std::uint8_t>& stream, const std::vector<std::uint8_t>& want) {
  std::vector<std::uint8_t> got(want.size() + 16);  // room for more: a longer stream would show
  uLongf n = uLongf(got.size());
  const int rv = uncompress(got.data(), &n, stream.data(), uLong(stream.size()));
  if (rv != Z_OK) return ::testing::AssertionFailure() << "uncompress: " << rv << " (" << stream.size() << " bytes)";
  got.resize(n);
  if (got != want) return ::testing::AssertionFailure() << "inflated to " << n << " bytes, not the " << want.size() << " given";
  return ::testing::AssertionSuccess();
}

// Deflater::halves builds one zlib stream from two coders: libdeflate's (its final block made
// non-final by reading the stream back) and ISA-L's. Inputs chosen for libdeflate's block kinds:
// fixed codes (a few bytes), dynamic (smooth), stored (noise), several blocks (large), and the
// split between noise and runs either way round.
TEST(ExrZipChunks, StreamOfTwoCodersInflatesToTheBytes) {
  std::mt19937 rng(21);
  auto noise = [&](std::size_t n) {
    std::vector<std::uint8_t> v(n);
    for (auto& b : v) b = std::uint8_t(rng());
    return v;
  };
  auto cat = [](std::vector<std::uint8_t> a, const std::vector<std::uint8_t>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  std::vector<std::uint8_t> smooth(200000);
  for (std::size_t i = 0; i < smooth.size(); ++i) smooth[i] = std::uint8_t(128 + (i % 97 == 0 ? rng() % 7 : 0));
  std::vector<std::uint8_t> text;  // short repeats at many distances: dynamic blocks, many matches
  while (text.size() < 300000) {
    const std::size_t back = 1 + rng() % std::min<std::size_t>(text.size() + 1, 30000);
    for (std::size_t k = 0, len = 3 + rng() % 40; k < len; ++k)
      text.push_back(text.size() >= back && rng() % 8 ? text[text.size() - back] : std::uint8_t('a' + rng() % 26));
  }
  std::vector<std::uint8_t> words;  // 60 bytes a half: libdeflate 1.14 writes fixed codes for that
  const std::string sentence = "the cat sat on the mat, the rat sat on the hat; ";
  for (std::size_t i = 0; i < 120; ++i) words.push_back(std::uint8_t(sentence[i % sentence.size()]));
  const std::vector<std::pair<std::string, std::vector<std::uint8_t>>> cases = {
      {"2 zero bytes", std::vector<std::uint8_t>(2, 0)},
      {"all zero, 16 lines of 1920 half RGBA + Z", std::vector<std::uint8_t>(16 * 1920 * 12, 0)},
      {"all 128 (predicted flat)", std::vector<std::uint8_t>(50000, 128)},
      {"a few bytes", {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}},
      {"short words", words},
      {"smooth", smooth},
      {"text-like, several blocks", text},
      {"noise then zeros", cat(noise(40000), std::vector<std::uint8_t>(40000, 0))},
      {"zeros then noise", cat(std::vector<std::uint8_t>(40000, 0), noise(40000))},
      {"noise then text", cat(noise(150000), std::vector<std::uint8_t>(text.begin(), text.begin() + 150000))},
      {"odd length", cat(text, {7})},
  };
  for (const auto& [name, bytes] : cases) {
    for (const int level : {1, 6}) {
      SCOPED_TRACE(name + ", level " + std::to_string(level));
      const std::vector<std::uint8_t> z = exr_zip::zlib_by_halves(bytes.data(), bytes.size(), level);
      if (bytes.size() > 64) {
        ASSERT_FALSE(z.empty()) << "every case but the smallest compresses";
        EXPECT_LT(z.size(), bytes.size());
      }
      if (!z.empty()) {
        EXPECT_TRUE(inflates_to(z, bytes));
      }
    }
  }
  // Many small inputs of varied statistics: block headers of every shape (code-length codes of 4
  // to 19 lengths, one or many distance codes), each read back and inflated.
  int streams = 0;
  for (unsigned seed = 0; seed < 400; ++seed) {
    std::mt19937 r(seed);
    const std::size_t n = 64 + r() % 6000;
    const unsigned alphabet = 2 + unsigned(r() % 254), repeat = unsigned(r() % 16);
    std::vector<std::uint8_t> v;
    while (v.size() < n) {
      if (v.size() > 8 && r() % 16 < repeat) {
        const std::size_t back = 1 + r() % std::min<std::size_t>(v.size(), 4000);
        for (std::size_t k = 0, len = 3 + r() % 30; k < len && v.size() < n; ++k) v.push_back(v[v.size() - back]);
      } else {
        v.push_back(std::uint8_t(r() % alphabet * (256 / alphabet)));
      }
    }
    const std::vector<std::uint8_t> z = exr_zip::zlib_by_halves(v.data(), v.size(), 1 + int(seed % 3) * 4);
    if (z.empty()) continue;
    ++streams;
    ASSERT_TRUE(inflates_to(z, v)) << "seed " << seed << ", " << n << " bytes";
  }
  EXPECT_GT(streams, 300);
  // Pure noise does not shrink: no stream (compress_parts then stores the chunk as it is).
  const std::vector<std::uint8_t> random = noise(30000);
  EXPECT_TRUE(exr_zip::zlib_by_halves(random.data(), random.size(), 1).empty());
  EXPECT_THROW(exr_zip::zlib_by_halves(random.data(), 1, 1), std::invalid_argument);
}

// The stream reader on another encoder's streams: zlib's, raw, every strategy and a few levels. A
// full flush after the first part byte-aligns it, so the final block (the second part, small enough
// for one block) starts exactly there and ends in the last byte. Broken streams are refused.
TEST(ExrZipChunks, FinalBlockFoundInZlibsStreams) {
  std::mt19937 rng(5);
  int checked = 0;
  for (const int strategy : {Z_DEFAULT_STRATEGY, Z_FILTERED, Z_HUFFMAN_ONLY, Z_RLE, Z_FIXED}) {
    for (const int level : {1, 6, 9}) {
      for (int trial = 0; trial < 8; ++trial) {
        const std::size_t n1 = rng() % 40000, n2 = 1 + rng() % 3000;
        const unsigned alphabet = 2 + unsigned(rng() % 254);
        std::vector<std::uint8_t> v(n1 + n2);
        for (std::size_t i = 0; i < v.size(); ++i)
          v[i] = i > 4 && rng() % 3 == 0 ? v[i - 1 - rng() % 4] : std::uint8_t(rng() % alphabet);
        z_stream z{};
        ASSERT_EQ(deflateInit2(&z, level, Z_DEFLATED, -15, 8, strategy), Z_OK);
        std::vector<std::uint8_t> out(2 * v.size() + 1024);
        z.next_in = v.data();
        z.avail_in = uInt(n1);
        z.next_out = out.data();
        z.avail_out = uInt(out.size());
        ASSERT_EQ(deflate(&z, Z_FULL_FLUSH), Z_OK);
        const std::size_t flushed = z.total_out;
        z.avail_in = uInt(n2);
        ASSERT_EQ(deflate(&z, Z_FINISH), Z_STREAM_END);
        const std::size_t total = z.total_out;
        deflateEnd(&z);
        std::size_t header_bit = 0, end_bit = 0;
        SCOPED_TRACE("strategy " + std::to_string(strategy) + " level " + std::to_string(level) + " trial " +
                     std::to_string(trial));
        ASSERT_TRUE(exr_zip::find_final_block(out.data(), total, header_bit, end_bit));
        EXPECT_EQ(header_bit, 8 * flushed);
        EXPECT_EQ((end_bit + 7) / 8, total);
        std::size_t h2 = 0, e2 = 0;
        EXPECT_FALSE(exr_zip::find_final_block(out.data(), total - 1 - (total - 1) / 2, h2, e2)) << "cut short";
        ++checked;
      }
    }
  }
  EXPECT_EQ(checked, 5 * 3 * 8);
  const std::uint8_t reserved[] = {0x07, 0, 0};  // BFINAL 1, BTYPE 11: reserved
  std::size_t h = 0, e = 0;
  EXPECT_FALSE(exr_zip::find_final_block(reserved, sizeof reserved, h, e));
}

// ---- Our own deflate coder (render/image/deflate_writer.h) ----------------------------------

// zlib's raw inflate (no header) of s, which must end exactly where its deflate data does (a final
// block) and hold exactly `want`.
::testing::AssertionResult raw_inflates_to(const std::vector<std::uint8_t>& s, const std::vector<std::uint8_t>& want) {
  z_stream z{};
  if (inflateInit2(&z, -15) != Z_OK) return ::testing::AssertionFailure() << "inflateInit2";
  std::vector<std::uint8_t> got(want.size() + 16);
  z.next_in = const_cast<Bytef*>(s.data());
  z.avail_in = uInt(s.size());
  z.next_out = got.data();
  z.avail_out = uInt(got.size());
  const int rv = inflate(&z, Z_FINISH);
  const std::size_t used = s.size() - z.avail_in, n = z.total_out;
  const char* msg = z.msg;
  inflateEnd(&z);
  if (rv != Z_STREAM_END) return ::testing::AssertionFailure() << "inflate: " << rv << " " << (msg ? msg : "") << " after " << n << " bytes";
  if (used != s.size()) return ::testing::AssertionFailure() << "the final block ends at byte " << used << " of " << s.size();
  got.resize(n);
  if (got != want) return ::testing::AssertionFailure() << "inflated to " << n << " bytes, not the " << want.size() << " given";
  return ::testing::AssertionSuccess();
}

// DeflateWriter::compress into a buffer of `room` bytes with canaries after it; empty when it
// returned 0. Fails the test if a canary changed.
std::vector<std::uint8_t> writer_compress(DeflateWriter& w, const std::vector<std::uint8_t>& p, DeflateEnd end,
                                          std::size_t room) {
  std::vector<std::uint8_t> out(room + 64, 0xA5);
  const std::size_t n = w.compress(p.data(), p.size(), out.data(), room, end);
  for (std::size_t i = room; i < out.size(); ++i) EXPECT_EQ(out[i], 0xA5) << "written past room at " << i;
  out.resize(n);
  return out;
}

// Both ends of the coder's streams: final (inflates on its own) and sync-flushed (ends in an empty
// stored block, byte-aligned: a final stream appended to it inflates to both inputs). Edge cases,
// then a seeded sweep of varied statistics; the same DeflateWriter throughout (its table is never
// cleared between calls, which must not matter).
TEST(DeflateWriter, StreamsInflateToTheBytes) {
  std::mt19937 rng(5);
  auto noise = [&](std::size_t n, unsigned bits = 8) {
    std::vector<std::uint8_t> v(n);
    for (auto& b : v) b = std::uint8_t(rng() >> (32 - bits));
    return v;
  };
  std::vector<std::uint8_t> far(3 * 40000);  // a noisy block repeated at exactly the largest distance
  {
    const std::vector<std::uint8_t> a = noise(600);
    for (std::size_t i = 0; i < far.size(); ++i) far[i] = std::uint8_t(i % 32768 < 600 ? a[i % 32768] : rng());
  }
  std::vector<std::uint8_t> beyond(40000);  // repeated at 32769: just out of the window
  {
    const std::vector<std::uint8_t> a = noise(600);
    for (std::size_t i = 0; i < beyond.size(); ++i) beyond[i] = std::uint8_t(i % 32769 < 600 ? a[i % 32769] : rng());
  }
  std::vector<std::uint8_t> skewed;  // Fibonacci frequencies of bytes, shuffled
  {
    std::uint32_t f0 = 1, f1 = 1;
    for (int s = 0; s < 24; ++s, std::swap(f0, f1), f1 += f0)
      for (std::uint32_t k = 0; k < f0; ++k) skewed.push_back(std::uint8_t(s * 7));
    std::shuffle(skewed.begin(), skewed.end(), rng);
  }
  std::vector<std::uint8_t> periodic(70000);  // runs of period 1 to 4 and their mixture
  for (std::size_t i = 0; i < periodic.size(); ++i) periodic[i] = std::uint8_t((i / 5000) % 5 == 4 ? rng() : i % (1 + (i / 5000) % 4));
  exr_zip::PartSource line;  // one line of half RGBA + float Z of a render-like frame, as ZIPS codes it
  const Frame f = make_frame(1920, 2, 9, false);
  line.width = f.width;
  line.height = f.height;
  for (int c : {3, 2, 1, 0}) line.channels.push_back({exr_zip::Sample::half_from_float, f.rgba.data() + std::size_t(c) * f.pixel_count()});
  line.channels.push_back({exr_zip::Sample::float_bits, f.z.data()});
  const std::vector<std::pair<std::string, std::vector<std::uint8_t>>> cases = {
      {"empty", {}},
      {"1 byte", {42}},
      {"2 bytes", {0, 255}},
      {"all zero, several blocks", std::vector<std::uint8_t>(400000, 0)},
      {"all noise (stored)", noise(150000)},
      {"6-bit noise", noise(100000, 6)},
      {"a long run after noise", [&] { auto v = noise(1000); v.resize(300000, 7); return v; }()},
      {"max-distance matches", far},
      {"just beyond the window", beyond},
      {"skewed", skewed},
      {"periodic runs", periodic},
      {"1-line ZIPS chunk", exr_zip::transformed_chunk(line, exr_zip::kZipsLines, 1)},
      {"16-line ZIP chunk", exr_zip::transformed_chunk(line, exr_zip::kZipLines, 0)},
  };
  DeflateWriter w;
  const std::vector<std::uint8_t> tail = noise(3000, 3);
  for (const auto& [name, bytes] : cases) {
    SCOPED_TRACE(name);
    const std::size_t room = bytes.size() + bytes.size() / 8 + 64;
    const std::vector<std::uint8_t> z = writer_compress(w, bytes, DeflateEnd::final_block, room);
    ASSERT_FALSE(z.empty());
    EXPECT_TRUE(raw_inflates_to(z, bytes));
    DeflateWriter fresh;  // the stream depends on the input alone, not on what `w` coded before
    EXPECT_EQ(writer_compress(fresh, bytes, DeflateEnd::final_block, room), z);
    // At most the stored size: 5 bytes a block (a block codes 16384 tokens, so a stored one 16384 bytes).
    EXPECT_LE(z.size(), bytes.size() + 5 * (bytes.size() / 16384 + 1)) << "at most stored blocks' size";
    std::vector<std::uint8_t> s = writer_compress(w, bytes, DeflateEnd::sync_flush, room);
    ASSERT_GE(s.size(), 5u);
    EXPECT_EQ(std::vector<std::uint8_t>(s.end() - 4, s.end()), (std::vector<std::uint8_t>{0, 0, 0xff, 0xff}));
    const std::vector<std::uint8_t> t = writer_compress(w, tail, DeflateEnd::final_block, 4096);
    s.insert(s.end(), t.begin(), t.end());
    std::vector<std::uint8_t> both = bytes;
    both.insert(both.end(), tail.begin(), tail.end());
    EXPECT_TRUE(raw_inflates_to(s, both));
    // Room: 8 bytes more than the stream is enough, fewer give 0 (the bit writer stores whole words).
    EXPECT_EQ(writer_compress(w, bytes, DeflateEnd::final_block, z.size() + 8), z);
    EXPECT_TRUE(writer_compress(w, bytes, DeflateEnd::final_block, z.size() + 7).empty());
    EXPECT_TRUE(writer_compress(w, bytes, DeflateEnd::final_block, z.size() / 2).empty());
  }
  EXPECT_LT(writer_compress(w, far, DeflateEnd::final_block, far.size()).size(), far.size() - 2 * 590)
      << "the repeats at distance 32768 are found";
  // A seeded sweep: sizes, alphabets and repeat rates of every kind.
  for (unsigned seed = 0; seed < 200; ++seed) {
    std::mt19937 r(seed);
    const std::size_t n = r() % 4 == 0 ? r() % 64 : 64 + r() % 40000;
    const unsigned alphabet = 1 + unsigned(r() % 256), repeat = unsigned(r() % 16);
    std::vector<std::uint8_t> v;
    while (v.size() < n) {
      if (v.size() > 8 && r() % 16 < repeat) {
        const std::size_t back = 1 + r() % std::min<std::size_t>(v.size(), r() % 2 ? 8 : 33000);
        for (std::size_t k = 0, len = 1 + r() % (r() % 8 ? 30 : 400); k < len && v.size() < n; ++k) v.push_back(v[v.size() - back]);
      } else {
        v.push_back(std::uint8_t(r() % alphabet));
      }
    }
    const DeflateEnd end = seed % 2 ? DeflateEnd::final_block : DeflateEnd::sync_flush;
    std::vector<std::uint8_t> z = writer_compress(w, v, end, v.size() + v.size() / 8 + 64);
    if (end == DeflateEnd::sync_flush) z.insert(z.end(), {0x03, 0x00});  // a final empty block of fixed codes
    ASSERT_TRUE(raw_inflates_to(z, v)) << "seed " << seed << ", " << n << " bytes";
  }
}

// The coder's code lengths: complete (Kraft sum exactly 1), within the limit, a more frequent symbol
// never longer, and the optimum where the limit does not bind; Fibonacci frequencies (which an
// unlimited code gives 1..23 bits) cut to 15 and 7 bits.
TEST(DeflateWriter, HuffmanLengthsAreCompleteAndLimited) {
  auto check = [](const std::vector<std::uint32_t>& freq, int limit) {
    std::vector<std::uint8_t> len(freq.size(), 99);
    huffman_code_lengths(freq.data(), int(freq.size()), limit, len.data());
    std::uint64_t kraft = 0, bits = 0;
    for (std::size_t s = 0; s < freq.size(); ++s) {
      EXPECT_EQ(len[s] == 0, freq[s] == 0) << "symbol " << s;
      EXPECT_LE(int(len[s]), limit) << "symbol " << s;
      if (len[s]) kraft += std::uint64_t(1) << (limit - len[s]);
      bits += std::uint64_t(freq[s]) * len[s];
      for (std::size_t t = 0; t < freq.size(); ++t) {
        if (freq[t] > freq[s] && freq[s]) {
          EXPECT_LE(len[t], len[s]) << t << " vs " << s;
        }
      }
    }
    EXPECT_EQ(kraft, std::uint64_t(1) << limit) << "a complete code";
    return bits;
  };
  std::vector<std::uint32_t> fib(24), fib19(19);
  fib[0] = fib[1] = 1;
  for (std::size_t s = 2; s < fib.size(); ++s) fib[s] = fib[s - 1] + fib[s - 2];
  std::copy(fib.begin(), fib.begin() + 19, fib19.begin());
  check(fib, 15);
  check(fib19, 7);
  fib.resize(286, 0);  // unused symbols around the used ones
  std::swap(fib[3], fib[200]);
  check(fib, 15);
  // Where the limit does not bind, the optimum: frequencies 1, 1, 2, 4 take lengths 3, 3, 2, 1.
  EXPECT_EQ(check({1, 1, 2, 4}, 15), 3u + 3u + 4u + 4u);
  EXPECT_EQ(check({5, 5}, 1), 10u);
  EXPECT_EQ(check({0, 3, 0, 0, 3, 3, 3}, 2), 24u);  // four symbols, two bits each
  std::uint8_t len[3];
  const std::uint32_t one[3] = {0, 7, 0};
  EXPECT_THROW(huffman_code_lengths(one, 3, 15, len), std::invalid_argument);  // one symbol used
  const std::uint32_t three[3] = {1, 1, 1};
  EXPECT_THROW(huffman_code_lengths(three, 3, 1, len), std::invalid_argument);  // 3 codes in 1 bit
}

// The two zlib streams built on it (Deflater::greedy and greedy_halves), inflated by zlib.
TEST(DeflateWriter, GreedyZlibStreamsInflateToTheBytes) {
  std::mt19937 rng(8);
  std::vector<std::uint8_t> smooth(200000), random(30000);
  for (std::size_t i = 0; i < smooth.size(); ++i) smooth[i] = std::uint8_t(128 + (i % 97 == 0 ? rng() % 7 : 0));
  for (auto& b : random) b = std::uint8_t(rng());
  for (const bool isal_second : {false, true}) {
    SCOPED_TRACE(isal_second ? "greedy_halves" : "greedy");
    for (const auto& v : {std::vector<std::uint8_t>(2, 0), std::vector<std::uint8_t>(301, 9), smooth}) {
      const std::vector<std::uint8_t> z = exr_zip::zlib_by_greedy(v.data(), v.size(), isal_second);
      if (v.size() > 64) {
        ASSERT_FALSE(z.empty());
      }
      if (!z.empty()) {
        EXPECT_TRUE(inflates_to(z, v)) << v.size() << " bytes";
      }
    }
    EXPECT_TRUE(exr_zip::zlib_by_greedy(random.data(), random.size(), isal_second).empty()) << "noise does not shrink";
  }
  for (const std::size_t n : {0, 1}) EXPECT_TRUE(exr_zip::zlib_by_greedy(random.data(), n, false).empty()) << "no room in n - 1 bytes";
}

// Chunks of half RGBA + float Z by Deflater::halves, inflated by zlib and undone by the spec's
// transform: all-zero and all-noise chunks, a 1-line chunk (ZIPS), a width-1 image, a short last chunk.
TEST(ExrZipChunks, HalvesChunksUndoToThePackedBytes) {
  for (const auto deflater : {exr_zip::Deflater::halves, exr_zip::Deflater::greedy, exr_zip::Deflater::greedy_halves})
  for (const auto& [w, h, noisy] : {std::tuple{64, 16, false}, {64, 16, true}, {1, 40, false}, {1, 3, true},
                                     {333, 21, false}, {1920, 17, false}}) {
    Frame f = make_frame(w, h, unsigned(w + h), noisy);
    Frame zero = f;
    std::fill(zero.rgba.begin(), zero.rgba.end(), 0.0f);
    std::fill(zero.z.begin(), zero.z.end(), 0.0f);
    for (const Frame* g : {&f, &zero}) {
      exr_zip::PartSource part;
      part.width = w;
      part.height = h;
      part.deflater = deflater;
      part.channels = {{exr_zip::Sample::half_from_float, g->rgba.data() + 3 * g->pixel_count()},
                       {exr_zip::Sample::half_from_float, g->rgba.data()},
                       {exr_zip::Sample::float_bits, g->z.data()}};
      for (int lines : {exr_zip::kZipLines, exr_zip::kZipsLines}) {
        SCOPED_TRACE(std::to_string(w) + "x" + std::to_string(h) + (g == &zero ? " zero" : noisy ? " noisy" : " smooth") +
                     " lines " + std::to_string(lines) + " deflater " + std::to_string(int(deflater)));
        const auto out = exr_zip::compress_parts({part}, lines, 1, 2);
        for (int c = 0; c < exr_zip::chunk_count(part, lines); ++c) {
          const std::vector<std::uint8_t> raw = exr_zip::pack_chunk(part, lines, c);
          const std::vector<std::uint8_t>& chunk = out.at(0).at(std::size_t(c));
          if (g == &zero && raw.size() >= 4096) {  // a zero chunk is runs: a few dozen bytes
            EXPECT_LT(chunk.size(), raw.size() / 10) << "chunk " << c;
          }
          EXPECT_EQ(undo_zip(chunk, raw.size()), raw) << "chunk " << c;
        }
      }
    }
  }
}

// The spec's transform undone (the inverse predictor, then the halves interleaved), written here.
std::vector<std::uint8_t> undo_transform(std::vector<std::uint8_t> p) {
  for (std::size_t i = 1; i < p.size(); ++i) p[i] = std::uint8_t(p[i] + p[i - 1] - 128);
  std::vector<std::uint8_t> out(p.size());
  const std::size_t half = (p.size() + 1) / 2;
  for (std::size_t i = 0; i < p.size(); ++i) out[i] = (i % 2 == 0) ? p[i / 2] : p[half + i / 2];
  return out;
}

TEST(ExrZipChunks, TransformUndoesToThePackedBytesAtEveryWidth) {
  // Widths around the 32-byte vector steps of the split (16 halves, 8 floats) and the tail that
  // overlaps the last step; every sample kind, alone and mixed, so that each line's first byte
  // follows the previous channel's last.
  for (int w : {1, 2, 3, 7, 8, 9, 15, 16, 17, 18, 31, 33, 47, 64, 100, 257}) {
    const Frame f = make_frame(w, 19, unsigned(w), w % 2 == 1);
    std::vector<std::uint16_t> hb(f.pixel_count());
    for (std::size_t i = 0; i < hb.size(); ++i) hb[i] = std::uint16_t(0x9e37u * i + 0x3c00u);
    using S = exr_zip::Sample;
    const std::vector<std::vector<exr_zip::ChannelSource>> mixes = {
        {{S::half_bits, hb.data()}},
        {{S::half_from_float, f.rgba.data()}},
        {{S::float_bits, f.z.data()}},
        {{S::uint_bits, f.id.data()}},
        {{S::half_from_float, f.rgba.data() + f.pixel_count()}, {S::half_bits, hb.data()}, {S::float_bits, f.normal.data()},
         {S::uint_bits, f.id.data()}, {S::half_bits, hb.data()}}};
    for (std::size_t m = 0; m < mixes.size(); ++m) {
      exr_zip::PartSource part;
      part.width = w;
      part.height = f.height;
      part.channels = mixes[m];
      for (int lines : {exr_zip::kZipLines, exr_zip::kZipsLines})
        for (int c = 0; c < exr_zip::chunk_count(part, lines); ++c)
          ASSERT_EQ(undo_transform(exr_zip::transformed_chunk(part, lines, c)), exr_zip::pack_chunk(part, lines, c))
              << "width " << w << " mix " << m << " lines " << lines << " chunk " << c;
    }
  }
}

TEST(ExrZipChunks, HalfFromFloatRoundsAsImath) {
  // Every exponent and sign with mantissas at the rounding boundaries (ties, carries into the
  // exponent, the subnormal and overflow edges) and random ones, NaNs with and without payload
  // bits that survive the shift, infinities; pack_chunk rounds with Imath::half itself.
  std::vector<std::uint32_t> bits;
  std::mt19937 rng(9);
  for (std::uint32_t sign : {0u, 0x80000000u})
    for (std::uint32_t e = 0; e < 256; ++e)
      for (std::uint32_t m : {0u, 1u, 0xfffu, 0x1000u, 0x1001u, 0x1fffu, 0x2000u, 0x3000u, 0x5000u, 0x7fe000u,
                              0x7fefffu, 0x7ff000u, 0x7fffffu, std::uint32_t(rng()) & 0x7fffffu,
                              std::uint32_t(rng()) & 0x7fffffu, std::uint32_t(rng()) & 0x7fffffu})
        bits.push_back(sign | (e << 23) | m);
  for (std::uint32_t b : {0x33000000u, 0x33000001u, 0x387fffffu, 0x38800000u, 0x477fefffu, 0x477ff000u, 0x7f800000u,
                          0x7f800001u, 0x7f801fffu, 0x7f802000u, 0x7fc00000u, 0xffc00001u})
    bits.push_back(b);
  while (bits.size() % 64) bits.push_back(std::uint32_t(rng()));
  std::vector<float> v(bits.size());
  std::memcpy(v.data(), bits.data(), 4 * bits.size());
  exr_zip::PartSource part;
  part.width = 64;
  part.height = int(bits.size() / 64);
  part.channels = {{exr_zip::Sample::half_from_float, v.data()}};
  for (int c = 0; c < exr_zip::chunk_count(part, exr_zip::kZipLines); ++c)
    ASSERT_EQ(undo_transform(exr_zip::transformed_chunk(part, exr_zip::kZipLines, c)),
              exr_zip::pack_chunk(part, exr_zip::kZipLines, c))
        << "chunk " << c;
  // And the rounding itself against hand values: 1 + 2^-11 is a tie (to even: 1.0), 1 + 3 * 2^-11
  // rounds up, 2^-25 is a tie between 0 and the smallest subnormal (to 0), 65520 overflows.
  const std::vector<float> hand = {1.0f + 0x1p-11f, 1.0f + 3 * 0x1p-11f, 0x1p-25f, 0x1.8p-25f, 65519.0f, 65520.0f};
  const std::vector<std::uint8_t> want = {0x00, 0x3c, 0x02, 0x3c, 0x00, 0x00, 0x01, 0x00, 0xff, 0x7b, 0x00, 0x7c};
  exr_zip::PartSource h;
  h.width = int(hand.size());
  h.height = 1;
  h.channels = {{exr_zip::Sample::half_from_float, hand.data()}};
  EXPECT_EQ(undo_transform(exr_zip::transformed_chunk(h, 1, 0)), want);
}

TEST(ExrZipChunks, ReusedScratchGivesTheSameChunks) {
  // Scratch outlives a call: a later call at another level, or on a larger or smaller frame,
  // must give what a first call gives.
  const Frame big = make_frame(300, 40, 5, false), small = make_frame(9, 5, 6, false);
  auto part_of = [](const Frame& f) {
    exr_zip::PartSource p;
    p.width = f.width;
    p.height = f.height;
    p.deflater = exr_zip::Deflater::halves;
    p.channels = {{exr_zip::Sample::half_from_float, f.rgba.data()}, {exr_zip::Sample::float_bits, f.z.data()}};
    return p;
  };
  const auto small4 = exr_zip::compress_parts({part_of(small)}, exr_zip::kZipLines, 4, 2);
  const auto big1 = exr_zip::compress_parts({part_of(big)}, exr_zip::kZipLines, 1, 2);
  const auto big4 = exr_zip::compress_parts({part_of(big)}, exr_zip::kZipLines, 4, 2);
  EXPECT_NE(big1, big4) << "the levels differ on this frame";
  EXPECT_EQ(exr_zip::compress_parts({part_of(small)}, exr_zip::kZipLines, 4, 2), small4);
  EXPECT_EQ(exr_zip::compress_parts({part_of(big)}, exr_zip::kZipLines, 1, 2), big1);
  EXPECT_EQ(exr_zip::compress_parts({part_of(big)}, exr_zip::kZipLines, 4, 1), big4);
}

// ---- encode_exr through the ZIP path ---------------------------------------------------------

TEST(ExrZipEncode, DecodesBitExactForEveryTypeSizeAndThreadCount) {
  ThreadsGuard guard;
  for (const auto& [w, h] : {std::pair{1, 1}, {17, 33}, {64, 16}, {40, 17}, {3, 200}}) {
    for (const bool noisy : {false, true}) {
      const Frame f = make_frame(w, h, unsigned(w * 131 + h), noisy);
      for (const auto pt : {PixelType::half, PixelType::float32}) {
        for (const std::string comp : {"zip", "zips"}) {
          for (const int threads : {1, 2, 5}) {
            set_exr_threads(threads);
            const std::string ctx = std::to_string(w) + "x" + std::to_string(h) + (noisy ? " noisy " : " smooth ") +
                                    pixel_type_name(pt) + " " + comp + " threads " + std::to_string(threads);
            expect_decodes_to(encode_exr({f}, with(kAll, pt, comp), false), f, pt, ctx);
          }
        }
      }
    }
  }
}

TEST(ExrZipEncode, DevicePackedHalvesEncodeAsTheirFloats) {
  Frame f = make_frame(23, 18, 5, false);
  Frame packed = f;
  packed.rgba_half.resize(packed.rgba.size());
  for (std::size_t i = 0; i < packed.rgba.size(); ++i) packed.rgba_half[i] = float_to_half(packed.rgba[i]);
  packed.rgba.clear();
  const Outputs o = with(kAll, PixelType::half, "zip");
  EXPECT_EQ(encode_exr({packed}, o, false), encode_exr({f}, o, false));
  expect_decodes_to(encode_exr({packed}, o, false), f, PixelType::half, "packed");
}

TEST(ExrZipEncode, SameFramesAndHeaderAsOpenExrsWriter) {
  const Frame f = make_frame(29, 41, 6, false);
  for (const auto pt : {PixelType::half, PixelType::float32}) {
    for (const std::string comp : {"zip", "zips"}) {
      SCOPED_TRACE(std::string(pixel_type_name(pt)) + " " + comp);
      const Outputs o = with(kAll, pt, comp);
      const auto ours = encode_exr({f}, o, false), theirs = encode_exr({f}, o, false, openexr_writer());
      EXPECT_NE(ours, theirs);  // different deflate streams: the comparison below means something
      const Frame a = decode_exr(ours, {}).at(0), b = decode_exr(theirs, {}).at(0);
      EXPECT_TRUE(bits_equal(a.rgba, b.rgba, "rgba"));
      EXPECT_TRUE(bits_equal(a.z, b.z, "z"));
      EXPECT_TRUE(bits_equal(a.id, b.id, "id"));
      EXPECT_TRUE(bits_equal(a.albedo, b.albedo, "albedo"));
      EXPECT_EQ(a.attributes, b.attributes);
      const ExrPartInfo x = inspect_exr(ours).at(0), y = inspect_exr(theirs).at(0);
      EXPECT_EQ(x.name, y.name);
      EXPECT_EQ(x.compression, comp);
      EXPECT_EQ(x.compression, y.compression);
      EXPECT_EQ(x.string_attributes, y.string_attributes);
      EXPECT_TRUE(x.has_world_to_camera && x.has_world_to_ndc);
      ASSERT_EQ(x.channels.size(), y.channels.size());
      for (std::size_t i = 0; i < x.channels.size(); ++i) {
        EXPECT_EQ(x.channels[i].name, y.channels[i].name);
        EXPECT_EQ(x.channels[i].type, y.channels[i].type);
      }
    }
  }
}

TEST(ExrZipEncode, MultiPartBatch) {
  std::vector<Frame> frames;
  for (int i = 0; i < 3; ++i) frames.push_back(make_frame(17, 33, unsigned(10 + i), i == 1));
  for (const std::string comp : {"zip", "zips"}) {
    const auto bytes = encode_exr(frames, with(kAll, PixelType::half, comp), true);
    const auto back = decode_exr(bytes, {});
    ASSERT_EQ(back.size(), 3u);
    const auto infos = inspect_exr(bytes);
    for (int i = 0; i < 3; ++i) {
      char name[16];
      std::snprintf(name, sizeof name, "frame%04d", i);
      EXPECT_EQ(infos.at(std::size_t(i)).name, name);
      EXPECT_TRUE(bits_equal(back[std::size_t(i)].rgba, as_half(frames[std::size_t(i)].rgba), "rgba"));
      EXPECT_TRUE(bits_equal(back[std::size_t(i)].id, frames[std::size_t(i)].id, "id"));
      EXPECT_TRUE(bits_equal(back[std::size_t(i)].z, frames[std::size_t(i)].z, "z"));
    }
    const auto theirs = decode_exr(encode_exr(frames, with(kAll, PixelType::half, comp), true, openexr_writer()), {});
    for (int i = 0; i < 3; ++i)
      EXPECT_TRUE(bits_equal(back[std::size_t(i)].normal, theirs[std::size_t(i)].normal, "n"));
  }
  EXPECT_EQ(inspect_exr(encode_exr({frames[0]}, kAll, true)).at(0).name, "frame0000");
}

// The default (half colour's ZIP: our own coder; ZIPS: libdeflate at kDefaultExrZipLevel; float
// colour: ISA-L) against OpenEXR's writer on a render-like frame: the issue allows 5 % growth at most.
TEST(ExrZipEncode, DefaultSizeWithinFivePercentOfOpenExrs) {
  Frame f = make_frame(480, 270, 7, false);
  for (const auto pt : {PixelType::half, PixelType::float32}) {
    for (const std::string comp : {"zip", "zips"}) {
      Outputs o;  // rgba + z, as the default request
      o.pixel_type = pt;
      o.compression = comp;
      const double ours = double(encode_exr({f}, o, false).size());
      const double theirs = double(encode_exr({f}, o, false, openexr_writer()).size());
      EXPECT_LE(ours, 1.05 * theirs) << pixel_type_name(pt) << " " << comp << ": " << ours << " vs " << theirs;
    }
  }
}

// Float colour through ISA-L and through libdeflate: different streams, the same frame bit for bit,
// for every channel type, ZIP and ZIPS, smooth and noisy (stored) chunks, one and several threads.
TEST(ExrZipEncode, FloatColourByIsalDecodesBitExact) {
  ThreadsGuard guard;
  ExrEncodeOptions libdeflate;
  libdeflate.deflater = ExrEncodeOptions::Deflater::libdeflate;
  for (const bool noisy : {false, true}) {
    for (const std::string comp : {"zip", "zips"}) {
      for (const int threads : {1, 3}) {
        set_exr_threads(threads);
        const Frame f = make_frame(61, 37, noisy ? 11u : 12u, noisy);
        const Outputs o = with(kAll, PixelType::float32, comp);
        const auto isal = encode_exr({f}, o, false), other = encode_exr({f}, o, false, libdeflate);
        const std::string ctx = comp + (noisy ? " noisy" : " smooth") + " threads " + std::to_string(threads);
        if (exr_zip::isal_available() && !noisy) {
          EXPECT_NE(isal, other) << ctx;  // two encoders really ran
        }
        expect_decodes_to(isal, f, PixelType::float32, ctx + " isal");
        expect_decodes_to(other, f, PixelType::float32, ctx + " libdeflate");
      }
    }
  }
}

// Deflater::greedy: the default for half colour's ZIP (with or without ISA-L), not for ZIPS (libdeflate).
// Forced, greedy, greedy_halves and halves decode bit for bit for both colour types, ZIP and ZIPS,
// smooth and noisy; each gives the same bytes whatever ran before it in the process.
TEST(ExrZipEncode, GreedyIsHalfZipsDefaultAndEveryDeflaterDecodesBitExact) {
  ThreadsGuard guard;
  using D = ExrEncodeOptions::Deflater;
  ExrEncodeOptions libdeflate, greedy;
  libdeflate.deflater = D::libdeflate;
  greedy.deflater = D::greedy;
  const Frame smooth = make_frame(70, 45, 31, false);
  const Outputs zip = with(kAll, PixelType::half, "zip"), zips = with(kAll, PixelType::half, "zips");
  EXPECT_EQ(encode_exr({smooth}, zip, false), encode_exr({smooth}, zip, false, greedy));
  EXPECT_NE(encode_exr({smooth}, zip, false), encode_exr({smooth}, zip, false, libdeflate));
  EXPECT_EQ(encode_exr({smooth}, zips, false), encode_exr({smooth}, zips, false, libdeflate));
  std::vector<std::vector<std::uint8_t>> first;  // each deflater's file before the others ran
  for (const D d : {D::greedy, D::greedy_halves, D::halves}) {
    ExrEncodeOptions forced;
    forced.deflater = d;
    first.push_back(encode_exr({smooth}, zip, false, forced));
  }
  for (const D d : {D::greedy, D::greedy_halves, D::halves}) {
    ExrEncodeOptions forced;
    forced.deflater = d;
    for (const bool noisy : {false, true}) {
      const Frame f = make_frame(53, 40, noisy ? 32u : 33u, noisy);
      for (const auto pt : {PixelType::half, PixelType::float32}) {
        for (const std::string comp : {"zip", "zips"}) {
          for (const int threads : {1, 2}) {
            set_exr_threads(threads);
            const std::string ctx = "deflater " + std::to_string(int(d)) + " " + pixel_type_name(pt) + " " + comp +
                                    (noisy ? " noisy" : " smooth") + " threads " + std::to_string(threads);
            expect_decodes_to(encode_exr({f}, with(kAll, pt, comp), false, forced), f, pt, ctx);
          }
        }
      }
    }
  }
  std::size_t k = 0;
  for (const D d : {D::greedy, D::greedy_halves, D::halves}) {  // the same bytes after all the others
    ExrEncodeOptions forced;
    forced.deflater = d;
    for (const int threads : {1, 2}) {
      set_exr_threads(threads);
      EXPECT_EQ(encode_exr({smooth}, zip, false, forced), first[k]) << "deflater " << int(d) << " threads " << threads;
    }
    ++k;
  }
}

TEST(ExrZipEncode, LevelAndThreadsValidated) {
  const Frame f = make_frame(4, 4, 8, false);
  ExrEncodeOptions bad;
  bad.zip_level = 0;
  EXPECT_THROW(encode_exr({f}, kAll, false, bad), std::invalid_argument);
  bad.zip_level = 13;
  EXPECT_THROW(encode_exr({f}, kAll, false, bad), std::invalid_argument);
  ExrEncodeOptions best;
  best.zip_level = 12;
  expect_decodes_to(encode_exr({f}, kAll, false, best), f, PixelType::float32, "level 12");
  ThreadsGuard guard;
  set_exr_threads(0);
  EXPECT_EQ(exr_threads(), int(std::max(1u, std::thread::hardware_concurrency())));
  set_exr_threads(3);
  EXPECT_EQ(exr_threads(), 3);
  EXPECT_THROW(set_exr_threads(-2), std::invalid_argument);
  EXPECT_EQ(exr_threads(), 3);
}

}  // namespace
}  // namespace clshade
