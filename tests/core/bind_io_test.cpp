// The bind-data format: exact round trip, and a specific error for every kind of damage.
#include "ptframes/bind_io.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "fixtures.h"
#include "ptframes/deformer.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

BindTable sample_table() {
  Cage c = test::creased_cube();
  c.topology.vertex_sharpness = {{2, 3.5f}};
  c.topology.boundary = BoundaryInterpolation::EdgeAndCorner;
  c.topology.crease_method = CreaseMethod::Chaikin;
  c.topology.triangles = TriangleSubdivision::Smooth;
  c.topology.holes = {5};
  const std::vector<float> skin = test::random_points_around(c, 100, 0.1, 1);
  std::vector<float> tw(100), rw(100);
  for (int i = 0; i < 100; ++i) tw[i] = i / 99.f, rw[i] = 1 - i / 99.f;
  BindInputs in;
  in.translation_weights = tw;
  in.rotation_weights = rw;
  LimitSurfaceOptions so;
  so.isolation_level = 7;
  so.smooth_level = 5;
  BindOptions o;
  o.max_distance = 0.5;
  static const std::vector<int> sizes = {3, 4}, verts = {0, 1, 2, 3, 4, 5, 6};
  in.skin_face_sizes = sizes;
  in.skin_face_vertices = verts;  // some vertices stay unbound: the sentinel must round-trip too
  return test::bind_cage(c, skin, in, o, so);
}

using test::expect_error;

void put_u32(std::vector<uint8_t>& b, size_t at, uint32_t x) {
  for (int i = 0; i < 4; ++i) b[at + i] = uint8_t(x >> (8 * i));
}
/// Recomputes the checksum so a test can damage the content behind a valid checksum.
void reseal(std::vector<uint8_t>& b) {
  put_u32(b, 24, static_cast<uint32_t>(crc32(0, b.data() + 32, static_cast<uInt>(b.size() - 32))));
}

// Hosts that keep bind data in their own memory get the very same bytes, no more, no fewer: the
// buffer's guard bytes after the blob stay as they were.
TEST(BindIo, SerializingIntoCallerMemoryWritesTheSameBlob) {
  const BindTable t = sample_table();
  const std::vector<uint8_t> blob = serialize_bind_table(t);
  ASSERT_EQ(serialized_size(t), blob.size());
  std::vector<uint8_t> mem(blob.size() + 16, 0xAB);
  serialize_bind_table(t, mem.data());
  EXPECT_TRUE(std::equal(blob.begin(), blob.end(), mem.begin()));
  for (size_t i = blob.size(); i < mem.size(); ++i) EXPECT_EQ(mem[i], 0xAB) << "byte " << i;
}

TEST(BindIo, RoundTripIsExact) {
  const BindTable t = sample_table();
  ASSERT_GT(t.unbound_count(), 0u);
  const std::vector<uint8_t> blob = serialize_bind_table(t);
  const BindTable back = deserialize_bind_table(blob.data(), blob.size());
  EXPECT_TRUE(back == t);
  EXPECT_EQ(serialize_bind_table(back), blob);
  // And it deforms identically.
  auto a = std::make_shared<BindTable>(t), b = std::make_shared<BindTable>(back);
  std::vector<float> posed = t.rest_cage().positions;
  for (size_t i = 0; i < posed.size(); i += 3) posed[i + 2] += 0.2f * posed[i];
  DeformInputs in;
  in.cage_positions = posed;
  std::vector<float> oa(3 * t.skin_vertex_count()), ob(oa.size());
  Deformer(a, test::surface_of(*a)).deform(in, oa);
  Deformer(b, test::surface_of(*b)).deform(in, ob);
  EXPECT_EQ(oa, ob);
}

// The layout of format version 1, read back field by field with an independent little-endian
// reader: header (magic, version, header size, flags, payload size, CRC-32, reserved), the counts,
// then the cage, the skin and the per-vertex arrays. Files written by earlier builds stay
// readable only while this holds.
TEST(BindIo, LayoutOfVersionTwoIsLittleEndianFieldByField) {
  const BindTable t = sample_table();
  const std::vector<uint8_t> b = serialize_bind_table(t);
  size_t at = 0;
  auto u32 = [&] {
    uint32_t x = 0;
    for (int i = 0; i < 4; ++i) x |= uint32_t(b.at(at + i)) << (8 * i);
    at += 4;
    return x;
  };
  auto u64 = [&] {
    const uint64_t lo = u32();
    return lo | uint64_t(u32()) << 32;
  };
  auto f32 = [&] {
    const uint32_t x = u32();
    float f;
    std::memcpy(&f, &x, 4);
    return f;
  };
  EXPECT_EQ(std::string(b.begin(), b.begin() + 4), "PTFB");
  at = 4;
  EXPECT_EQ(u32(), 2u);   // version
  EXPECT_EQ(u32(), 32u);  // header size
  EXPECT_EQ(u32(), 0u);   // flags
  EXPECT_EQ(u64(), b.size() - 32);
  EXPECT_EQ(u32(),
            static_cast<uint32_t>(crc32(0, b.data() + 32, static_cast<uInt>(b.size() - 32))));
  EXPECT_EQ(u32(), 0u);  // reserved
  const CageTopology& topo = t.rest_cage().topology;
  EXPECT_EQ(u32(), uint32_t(topo.vertex_count));
  EXPECT_EQ(u32(), uint32_t(topo.face_count()));
  EXPECT_EQ(u32(), uint32_t(topo.face_vertices.size()));
  EXPECT_EQ(u32(), uint32_t(topo.edge_sharpness.size()));
  EXPECT_EQ(u32(), uint32_t(topo.vertex_sharpness.size()));
  EXPECT_EQ(u32(), uint32_t(topo.boundary));
  EXPECT_EQ(u32(), 7u);  // isolation level
  EXPECT_EQ(u32(), 5u);  // smooth level
  EXPECT_EQ(u64(), t.skin_vertex_count());
  EXPECT_EQ(u64(), t.skin_face_sizes().size());
  EXPECT_EQ(u64(), t.skin_face_vertices().size());
  EXPECT_EQ(u32(), 1u);  // crease method: Chaikin
  EXPECT_EQ(u32(), 1u);  // triangles: smooth
  EXPECT_EQ(u32(), uint32_t(topo.holes.size()));
  for (int x : topo.face_sizes) EXPECT_EQ(int32_t(u32()), x);
  for (int x : topo.face_vertices) EXPECT_EQ(int32_t(u32()), x);
  for (const EdgeSharpness& e : topo.edge_sharpness) {
    EXPECT_EQ(int32_t(u32()), e.v0);
    EXPECT_EQ(int32_t(u32()), e.v1);
    EXPECT_EQ(f32(), e.sharpness);
  }
  for (const VertexSharpness& c : topo.vertex_sharpness) {
    EXPECT_EQ(int32_t(u32()), c.vertex);
    EXPECT_EQ(f32(), c.sharpness);
  }
  for (int h : topo.holes) EXPECT_EQ(int32_t(u32()), h);
  for (float x : t.rest_cage().positions) EXPECT_EQ(f32(), x);
  for (float x : t.rest_skin()) EXPECT_EQ(f32(), x);
  for (const BoundLocation& l : t.locations()) {
    EXPECT_EQ(int32_t(u32()), l.ptex_face);
    EXPECT_EQ(f32(), l.u);
    EXPECT_EQ(f32(), l.v);
  }
  for (float x : t.translation_weights()) EXPECT_EQ(f32(), x);
  for (float x : t.rotation_weights()) EXPECT_EQ(f32(), x);
  for (int x : t.skin_face_sizes()) EXPECT_EQ(int32_t(u32()), x);
  for (int x : t.skin_face_vertices()) EXPECT_EQ(int32_t(u32()), x);
  EXPECT_EQ(at, b.size());
}

// A version-1 blob (the same layout without the version-2 rules and holes) loads, with OpenSubdiv's
// default rules: made here from a binding whose cage uses the defaults.
TEST(BindIo, VersionOneDataStillLoads) {
  const Cage c = test::creased_cube();
  const std::vector<float> skin = test::random_points_around(c, 50, 0.1, 3);
  const BindTable t = test::bind_cage(c, skin);
  std::vector<uint8_t> v1 = serialize_bind_table(t);
  // Header (32 bytes), 8 u32 and 3 u64 of counts, then the three version-2 u32 (no holes).
  const size_t extras = 32 + 8 * 4 + 3 * 8;
  v1.erase(v1.begin() + static_cast<std::ptrdiff_t>(extras),
           v1.begin() + static_cast<std::ptrdiff_t>(extras + 12));
  put_u32(v1, 4, 1);  // version
  const uint64_t payload = v1.size() - 32;
  put_u32(v1, 16, static_cast<uint32_t>(payload));
  put_u32(v1, 20, static_cast<uint32_t>(payload >> 32));
  reseal(v1);
  const BindTable back = deserialize_bind_table(v1.data(), v1.size());
  EXPECT_EQ(bind_data_version(v1.data(), v1.size()), 1u);
  const std::vector<uint8_t> v2 = serialize_bind_table(t);
  EXPECT_EQ(bind_data_version(v2.data(), v2.size()), kBindFormatVersion);
  EXPECT_TRUE(back == t);
  EXPECT_TRUE(back.rest_cage().topology.has_default_rules());
}

TEST(BindIo, BytesPerVertexWithinBudget) {
  const BindTable t = sample_table();
  const size_t cage_bytes =
      4 *
      (t.rest_cage().topology.face_sizes.size() + t.rest_cage().topology.face_vertices.size() +
       t.rest_cage().positions.size() + 3 * t.rest_cage().topology.edge_sharpness.size() +
       2 * t.rest_cage().topology.vertex_sharpness.size() + t.rest_cage().topology.holes.size());
  const size_t blob = serialize_bind_table(t).size();
  // header 32 bytes, counts and options 68 bytes, the two test skin faces 9 ints
  const double per_vertex = double(blob - cage_bytes - 32 - 68 - 36) / t.skin_vertex_count();
  EXPECT_LE(per_vertex, 64.0);
  EXPECT_EQ(per_vertex, 32.0);
}

TEST(BindIo, FileRoundTripAndNoPartialFile) {
  const std::string dir = ::testing::TempDir() + "/ptf_bind_io";
  std::filesystem::create_directories(dir);
  const BindTable t = sample_table();
  save_bind_table(t, dir + "/a.ptfb");
  EXPECT_TRUE(load_bind_table(dir + "/a.ptfb") == t);
  // Writing into a missing folder fails cleanly and leaves nothing behind.
  expect_error([&] { save_bind_table(t, dir + "/missing/b.ptfb"); }, ErrorCode::Io,
               "missing/b.ptfb");
  size_t files = 0;
  for (auto& e : std::filesystem::directory_iterator(dir)) files += e.is_regular_file();
  EXPECT_EQ(files, 1u);
  expect_error([&] { load_bind_table(dir + "/none.ptfb"); }, ErrorCode::Io, "cannot open");
}

TEST(BindIo, TruncatedAtEveryLengthIsRejected) {
  const std::vector<uint8_t> blob = serialize_bind_table(sample_table());
  for (size_t n = 0; n < blob.size(); n += std::max<size_t>(1, blob.size() / 97)) {
    try {
      deserialize_bind_table(blob.data(), n);
      FAIL() << "accepted " << n << " of " << blob.size() << " bytes";
    } catch (const Error& e) {
      EXPECT_TRUE(e.code() == ErrorCode::BindDataTruncated ||
                  e.code() == ErrorCode::BindDataCorrupt)
          << e.what();
    }
  }
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size() - 1); },
               ErrorCode::BindDataTruncated, "truncated");
}

TEST(BindIo, BadMagicIsRejected) {
  std::vector<uint8_t> blob = serialize_bind_table(sample_table());
  blob[0] = 'X';
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "bad magic");
}

TEST(BindIo, FlippedByteFailsTheChecksum) {
  std::vector<uint8_t> blob = serialize_bind_table(sample_table());
  blob[blob.size() / 2] ^= 0x10;
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "checksum");
}

TEST(BindIo, FutureVersionIsRefusedClearly) {
  std::vector<uint8_t> blob = serialize_bind_table(sample_table());
  put_u32(blob, 4, kBindFormatVersion + 1);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataVersion, "is newer than this ptframes reads");
  put_u32(blob, 4, 0);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "version 0");
}

TEST(BindIo, TrailingBytesAreRejected) {
  std::vector<uint8_t> blob = serialize_bind_table(sample_table());
  blob.push_back(0);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "trailing bytes");
}

TEST(BindIo, InconsistentCountsBehindAValidChecksumAreRejected) {
  std::vector<uint8_t> blob = serialize_bind_table(sample_table());
  put_u32(blob, 32 + 4, 7);  // face count 6 -> 7
  reseal(blob);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "sizes are inconsistent");
  blob = serialize_bind_table(sample_table());
  put_u32(blob, 32, 0xFFFFFFFFu);  // absurd vertex count
  reseal(blob);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "implausible");
}

TEST(BindIo, InvalidContentBehindAValidChecksumIsRejected) {
  const BindTable t = sample_table();
  std::vector<uint8_t> blob = serialize_bind_table(t);
  // First face vertex index -> out of range.
  const size_t face_vertices_at = 32 + 68 + 4 * t.rest_cage().topology.face_sizes.size();
  put_u32(blob, face_vertices_at, 99);
  reseal(blob);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "out of range");
  // A NaN rest-skin coordinate.
  blob = serialize_bind_table(t);
  const size_t n = t.skin_vertex_count();
  const size_t weights_at = blob.size() - 8 * n - 36;
  put_u32(blob, weights_at, 0x7FC00000u);  // NaN translation weight of vertex 0
  reseal(blob);
  expect_error([&] { deserialize_bind_table(blob.data(), blob.size()); },
               ErrorCode::BindDataCorrupt, "weight of skin vertex 0");
}

}  // namespace
}  // namespace ptf
