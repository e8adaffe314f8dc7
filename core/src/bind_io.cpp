// The bind-data format (bind_io.h). All integers little-endian; every size is checked against the
// blob length before it is used, so truncated or hostile input cannot make the reader allocate or
// read out of bounds.
#include "ptframes/bind_io.h"

#include <zlib.h>

#include <algorithm>
#include <cstddef>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>

#include "atomic_file.h"
#include "make_error.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

constexpr char kMagic[4] = {'P', 'T', 'F', 'B'};
constexpr uint32_t kHeaderSize = 32;
constexpr uint64_t kMaxCount = uint64_t(1) << 31;

class Writer {
 public:
  /// Writes into `out` (which has room for what is written), or only counts the bytes (null):
  /// the same sequence of calls sizes a blob and then fills it.
  explicit Writer(uint8_t* out = nullptr) : out_(out) {}
  void bytes(const uint8_t* b, size_t n) {
    if (out_ && n > 0) std::memcpy(out_ + size, b, n);  // an empty array's data() may be null
    size += n;
  }
  // Little-endian whatever the host.
  void u32(uint32_t x) {
    const uint8_t b[4] = {uint8_t(x), uint8_t(x >> 8), uint8_t(x >> 16), uint8_t(x >> 24)};
    bytes(b, 4);
  }
  void u64(uint64_t x) {
    u32(static_cast<uint32_t>(x));
    u32(static_cast<uint32_t>(x >> 32));
  }
  void i32(int32_t x) { u32(static_cast<uint32_t>(x)); }
  /// An array of 4-byte values (int32_t, float, or structs of them), as u32 each would write it:
  /// one copy on little-endian hosts (the per-skin-vertex arrays are most of a binding).
  template <class T>
  void words(const T* p, size_t n) {
    static_assert(sizeof(T) % 4 == 0, "4-byte words");
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    bytes(reinterpret_cast<const uint8_t*>(p), n * sizeof(T));
#else
    for (size_t i = 0; i < n * sizeof(T) / 4; ++i) {
      uint32_t x;
      std::memcpy(&x, reinterpret_cast<const uint8_t*>(p) + 4 * i, 4);
      u32(x);
    }
#endif
  }
  void f32(float x) {
    uint32_t b;
    std::memcpy(&b, &x, 4);
    u32(b);
  }
  size_t size = 0;  ///< bytes written (or counted) so far

 private:
  uint8_t* out_;
};

class Reader {
 public:
  Reader(const uint8_t* d, size_t n) : data(d), size(n) {}
  void need(uint64_t bytes) const {
    if (bytes > size - pos)
      throw make_error(ErrorCode::BindDataTruncated, "bind data is truncated (", size,
                       " bytes, more expected at offset ", pos, ")");
  }
  uint32_t u32() {
    need(4);
    uint32_t x = 0;
    for (int i = 0; i < 4; ++i) x |= uint32_t(data[pos + i]) << (8 * i);
    pos += 4;
    return x;
  }
  uint64_t u64() {
    const uint64_t lo = u32();
    return lo | (uint64_t(u32()) << 32);
  }
  int32_t i32() { return static_cast<int32_t>(u32()); }
  float f32() {
    const uint32_t b = u32();
    float x;
    std::memcpy(&x, &b, 4);
    return x;
  }
  const uint8_t* data;
  size_t size;
  size_t pos = 0;
};

uint32_t crc_of(const uint8_t* p, size_t n) {
  uLong crc = crc32(0L, Z_NULL, 0);
  // zlib takes uInt lengths: feed large payloads in chunks.
  while (n > 0) {
    const uInt chunk = static_cast<uInt>(std::min<size_t>(n, 1u << 30));
    crc = crc32(crc, p, chunk);
    p += chunk;
    n -= chunk;
  }
  return static_cast<uint32_t>(crc);
}

}  // namespace

namespace {

/// The payload's fields in order (the layout in bind_io.h).
void write_payload(const BindTable& t, Writer& w) {
  const CageTopology& topo = t.rest_cage().topology;
  w.u32(static_cast<uint32_t>(topo.vertex_count));
  w.u32(static_cast<uint32_t>(topo.face_count()));
  w.u32(static_cast<uint32_t>(topo.face_vertices.size()));
  w.u32(static_cast<uint32_t>(topo.edge_sharpness.size()));
  w.u32(static_cast<uint32_t>(topo.vertex_sharpness.size()));
  w.u32(static_cast<uint32_t>(topo.boundary));
  w.u32(static_cast<uint32_t>(t.surface_options().isolation_level));
  w.u32(static_cast<uint32_t>(t.surface_options().smooth_level));
  w.u64(t.skin_vertex_count());
  w.u64(t.skin_face_sizes().size());
  w.u64(t.skin_face_vertices().size());
  // Version 2: the subdivision rules beyond the boundary, and the holes.
  w.u32(static_cast<uint32_t>(topo.crease_method));
  w.u32(static_cast<uint32_t>(topo.triangles));
  w.u32(static_cast<uint32_t>(topo.holes.size()));
  for (int s : topo.face_sizes) w.i32(s);
  for (int v : topo.face_vertices) w.i32(v);
  for (const EdgeSharpness& e : topo.edge_sharpness) {
    w.i32(e.v0);
    w.i32(e.v1);
    w.f32(e.sharpness);
  }
  for (const VertexSharpness& c : topo.vertex_sharpness) {
    w.i32(c.vertex);
    w.f32(c.sharpness);
  }
  for (int h : topo.holes) w.i32(h);
  // BoundLocation is written as its fields in order: ptex face, u, v.
  static_assert(sizeof(BoundLocation) == 12 && offsetof(BoundLocation, u) == 4 &&
                    offsetof(BoundLocation, v) == 8,
                "BoundLocation is three packed 4-byte fields");
  w.words(t.rest_cage().positions.data(), t.rest_cage().positions.size());
  w.words(t.rest_skin().data(), t.rest_skin().size());
  w.words(t.locations().data(), t.locations().size());
  w.words(t.translation_weights().data(), t.translation_weights().size());
  w.words(t.rotation_weights().data(), t.rotation_weights().size());
  w.words(t.skin_face_sizes().data(), t.skin_face_sizes().size());
  w.words(t.skin_face_vertices().data(), t.skin_face_vertices().size());
}

}  // namespace

size_t serialized_size(const BindTable& table) {
  Writer count;
  write_payload(table, count);
  return kHeaderSize + count.size;
}

void serialize_bind_table(const BindTable& table, uint8_t* out) {
  Writer w(out + kHeaderSize);
  write_payload(table, w);
  Writer h(out);
  h.bytes(reinterpret_cast<const uint8_t*>(kMagic), 4);
  h.u32(kBindFormatVersion);
  h.u32(kHeaderSize);
  h.u32(0);  // flags
  h.u64(w.size);
  h.u32(crc_of(out + kHeaderSize, w.size));
  h.u32(0);  // reserved
}

std::vector<uint8_t> serialize_bind_table(const BindTable& table) {
  std::vector<uint8_t> blob(serialized_size(table));
  serialize_bind_table(table, blob.data());
  return blob;
}

BindTable deserialize_bind_table(const uint8_t* data, size_t size) {
  const uint32_t version = bind_data_version(data, size);
  Reader h(data, size);
  h.pos = 8;
  const uint32_t header_size = h.u32();
  if (header_size != kHeaderSize)
    throw make_error(ErrorCode::BindDataCorrupt, "bind data header size ", header_size,
                     " is invalid");
  h.u32();  // flags: none defined in version 1
  const uint64_t payload_size = h.u64();
  const uint32_t crc = h.u32();
  h.u32();
  if (payload_size > size - kHeaderSize)
    throw make_error(ErrorCode::BindDataTruncated, "bind data is truncated (", size - kHeaderSize,
                     " of ", payload_size, " payload bytes)");
  if (payload_size < size - kHeaderSize)
    throw Error(ErrorCode::BindDataCorrupt, "bind data has trailing bytes after its payload");
  const uint8_t* payload = data + kHeaderSize;
  if (crc_of(payload, payload_size) != crc)
    throw Error(ErrorCode::BindDataCorrupt, "bind data checksum mismatch (the data is corrupt)");

  Reader r(payload, payload_size);
  const uint64_t nv = r.u32(), nf = r.u32(), nfv = r.u32(), ne = r.u32(), nc = r.u32();
  const uint32_t boundary = r.u32(), isolation = r.u32(), smooth = r.u32();
  const uint64_t ns = r.u64(), nsf = r.u64(), nsfv = r.u64();
  // Version 1 had edge-only / edge-and-corner boundaries and OpenSubdiv's default rules.
  uint32_t crease_method = 0, triangles = 0;
  uint64_t nholes = 0;
  if (version >= 2) {
    crease_method = r.u32();
    triangles = r.u32();
    nholes = r.u32();
  }
  if (nholes > kMaxCount)
    throw Error(ErrorCode::BindDataCorrupt, "bind data counts are implausible");
  if (nv > kMaxCount || nf > kMaxCount || nfv > kMaxCount || ne > kMaxCount || nc > kMaxCount ||
      ns > kMaxCount || nsf > kMaxCount || nsfv > kMaxCount)
    throw Error(ErrorCode::BindDataCorrupt, "bind data counts are implausible");
  const uint64_t expected = r.pos + 4 * (nf + nfv + 3 * ne + 2 * nc + nholes + 3 * nv + 3 * ns +
                                         3 * ns + 2 * ns + nsf + nsfv);
  if (expected != payload_size)
    throw make_error(ErrorCode::BindDataCorrupt, "bind data sizes are inconsistent (payload of ",
                     payload_size, " bytes, counts need ", expected, ")");
  if (boundary > (version >= 2 ? 2u : 1u))
    throw Error(ErrorCode::BindDataCorrupt, "bind data boundary rule is unknown");
  if (crease_method > 1 || triangles > 1)
    throw Error(ErrorCode::BindDataCorrupt, "bind data subdivision rule is unknown");

  Cage cage;
  CageTopology& topo = cage.topology;
  topo.vertex_count = static_cast<int>(nv);
  topo.boundary = static_cast<BoundaryInterpolation>(boundary);
  topo.crease_method = static_cast<CreaseMethod>(crease_method);
  topo.triangles = static_cast<TriangleSubdivision>(triangles);
  topo.face_sizes.resize(nf);
  for (auto& s : topo.face_sizes) s = r.i32();
  topo.face_vertices.resize(nfv);
  for (auto& v : topo.face_vertices) v = r.i32();
  topo.edge_sharpness.resize(ne);
  for (auto& e : topo.edge_sharpness) {
    e.v0 = r.i32();
    e.v1 = r.i32();
    e.sharpness = r.f32();
  }
  topo.vertex_sharpness.resize(nc);
  for (auto& c : topo.vertex_sharpness) {
    c.vertex = r.i32();
    c.sharpness = r.f32();
  }
  topo.holes.resize(nholes);
  for (auto& h : topo.holes) h = r.i32();
  cage.positions.resize(3 * nv);
  for (auto& x : cage.positions) x = r.f32();
  std::vector<float> skin(3 * ns);
  for (auto& x : skin) x = r.f32();
  std::vector<BoundLocation> loc(ns);
  for (auto& l : loc) {
    l.ptex_face = r.i32();
    l.u = r.f32();
    l.v = r.f32();
  }
  std::vector<float> tw(ns), rw(ns);
  for (auto& x : tw) x = r.f32();
  for (auto& x : rw) x = r.f32();
  std::vector<int> sfs(nsf), sfv(nsfv);
  for (auto& x : sfs) x = r.i32();
  for (auto& x : sfv) x = r.i32();
  LimitSurfaceOptions surface;
  surface.isolation_level = static_cast<int>(std::min<uint32_t>(isolation, 1000));
  surface.smooth_level = static_cast<int>(std::min<uint32_t>(smooth, 1000));
  try {
    return BindTable(std::move(cage), surface, std::move(skin), std::move(loc), std::move(tw),
                     std::move(rw), std::move(sfs), std::move(sfv));
  } catch (const Error& e) {
    // A blob whose checksum matches but whose content is invalid was written wrongly or forged.
    throw make_error(ErrorCode::BindDataCorrupt, "bind data is invalid: ", e.what());
  }
}

void save_bind_table(const BindTable& table, const std::string& path) {
  const std::vector<uint8_t> blob = serialize_bind_table(table);
  detail::write_file_atomically(path, [&](std::ostream& os) {
    os.write(reinterpret_cast<const char*>(blob.data()), static_cast<std::streamsize>(blob.size()));
  });
}

BindTable load_bind_table(const std::string& path, uint32_t* version) {
  std::ifstream is(path, std::ios::binary);
  if (!is) throw make_error(ErrorCode::Io, "cannot open '", path, "'");
  std::vector<uint8_t> blob((std::istreambuf_iterator<char>(is)), std::istreambuf_iterator<char>());
  if (is.bad()) throw make_error(ErrorCode::Io, "cannot read '", path, "'");
  try {
    BindTable t = deserialize_bind_table(blob.data(), blob.size());
    if (version) *version = bind_data_version(blob.data(), blob.size());
    return t;
  } catch (const Error& e) {
    throw make_error(e.code(), path, ": ", e.what());
  }
}

uint32_t bind_data_version(const uint8_t* data, size_t size) {
  if (!data || size < 4)
    throw make_error(ErrorCode::BindDataTruncated, "bind data is truncated (", size,
                     " bytes, the header alone has 32)");
  if (std::memcmp(data, kMagic, 4) != 0)
    throw Error(ErrorCode::BindDataCorrupt, "not ptframes bind data (bad magic number)");
  if (size < 8)
    throw make_error(ErrorCode::BindDataTruncated, "bind data is truncated (", size,
                     " bytes, the header alone has 32)");
  const uint32_t version = uint32_t(data[4]) | uint32_t(data[5]) << 8 | uint32_t(data[6]) << 16 |
                           uint32_t(data[7]) << 24;
  if (version == 0) throw Error(ErrorCode::BindDataCorrupt, "bind data has format version 0");
  if (version > kBindFormatVersion)
    throw make_error(ErrorCode::BindDataVersion, "bind data format version ", version,
                     " is newer than this ptframes reads (up to ", kBindFormatVersion,
                     "); update ptframes or rebind");
  return version;
}

}  // namespace ptf
