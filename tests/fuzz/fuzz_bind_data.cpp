// libFuzzer target: the bind-data reader (deserialize_bind_table) and, for blobs it accepts, the
// deformer built from them. Half of the inputs get their checksum recomputed first, so mutations
// reach the payload parser instead of stopping at the CRC check.
#include <tbb/global_control.h>
#include <zlib.h>

#include <cstdint>
#include <cstring>
#include <memory>
#include <new>
#include <vector>

#include "ptframes/ptframes.h"

// One thread: every run of a seed explores the same inputs (TBB scheduling would otherwise vary the
// coverage feedback), so CI's fixed-seed run is reproducible.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  static tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<uint8_t> blob(data, data + size);
  if (size > 32 && (data[size - 1] & 1)) {
    const uLong crc = crc32(0, blob.data() + 32, static_cast<uInt>(blob.size() - 32));
    for (int i = 0; i < 4; ++i) blob[24 + i] = uint8_t(crc >> (8 * i));
  }
  try {
    auto table = std::make_shared<const ptf::BindTable>(
        ptf::deserialize_bind_table(blob.data(), blob.size()));
    if (table->skin_vertex_count() > 20000 || table->rest_cage().topology.vertex_count > 2000)
      return 0;  // valid but too big to deform within the fuzzer's time budget
    ptf::Deformer deformer(
        table, ptf::LimitSurface::create(table->rest_cage().topology, table->surface_options()));
    ptf::DeformInputs in;
    in.cage_positions = table->rest_cage().positions;
    std::vector<float> out(3 * table->skin_vertex_count());
    deformer.deform(in, out);
    for (float x : out)
      if (!(x == x)) __builtin_trap();  // the contract: never NaN for valid data
  } catch (const ptf::Error&) {
  } catch (const std::bad_alloc&) {
  }
  return 0;
}
