// libFuzzer target: the OBJ reader with OpenSubdiv crease tags (read_obj_cage via OpenMesh) and,
// for cages it accepts, the limit surface built from them.
#include <tbb/global_control.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <new>
#include <string>

#include "ptframes/mesh_io.h"
#include "ptframes/ptframes.h"

// One thread: every run of a seed explores the same inputs (TBB scheduling would otherwise vary the
// coverage feedback), so CI's fixed-seed run is reproducible.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  static tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = "/tmp/ptf_fuzz_obj_" + std::to_string(getpid()) + ".obj";
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  try {
    const ptf::Cage cage = ptf::read_obj_cage(path);
    if (cage.topology.face_count() <= 64) {
      ptf::LimitSurfaceOptions o;
      o.isolation_level = 4;
      o.smooth_level = 3;
      ptf::LimitSurface::create(cage.topology, o);
    }
  } catch (const ptf::Error&) {
  } catch (const std::bad_alloc&) {
  }
  return 0;
}
