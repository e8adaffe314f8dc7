# ptframes core inside Blender's build: installed by scripts/build_blender.sh as
# extern/ptframes/CMakeLists.txt, with the core sources copied next to it (extern/ptframes/core).
# Blender already found OpenSubdiv, TBB and zlib; Embree and OpenMesh come from Debian.
find_library(PTF_EMBREE_LIBRARY NAMES embree3 REQUIRED)
find_library(PTF_OPENMESH_LIBRARY NAMES OpenMeshCore REQUIRED)

set(PTF_CORE ${CMAKE_CURRENT_SOURCE_DIR}/core)
add_library(extern_ptframes STATIC
  ${PTF_CORE}/src/atomic_file.cpp
  ${PTF_CORE}/src/bind.cpp
  ${PTF_CORE}/src/bind_io.cpp
  ${PTF_CORE}/src/bind_table.cpp
  ${PTF_CORE}/src/cage.cpp
  ${PTF_CORE}/src/deformer.cpp
  ${PTF_CORE}/src/error.cpp
  ${PTF_CORE}/src/frame.cpp
  ${PTF_CORE}/src/limit_surface.cpp
  ${PTF_CORE}/src/mesh_io.cpp
)
target_include_directories(extern_ptframes
  PUBLIC ${PTF_CORE}/include
  PRIVATE ${PTF_CORE}/src)
target_include_directories(extern_ptframes SYSTEM PRIVATE
  ${OPENSUBDIV_INCLUDE_DIRS} ${TBB_INCLUDE_DIRS} ${ZLIB_INCLUDE_DIRS})
# The core is tuned at -O3 (its own build); Blender builds Release at -O2, which stops inlining the
# deform kernel's helpers.
target_compile_options(extern_ptframes PRIVATE -O3 -fno-math-errno)
target_link_libraries(extern_ptframes
  ${OPENSUBDIV_LIBRARIES} ${TBB_LIBRARIES} ${PTF_EMBREE_LIBRARY} ${PTF_OPENMESH_LIBRARY}
  ${ZLIB_LIBRARIES})
