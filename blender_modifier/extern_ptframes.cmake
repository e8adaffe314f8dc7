# ptframes core inside Blender's build: installed by scripts/build_blender.sh as
# extern/ptframes/CMakeLists.txt, with the core sources copied next to it (extern/ptframes/core).
# Blender already found OpenSubdiv, TBB and zlib; Embree comes from Debian. (The core's mesh I/O,
# on OpenMesh, is not built here: Blender reads meshes itself.)
find_library(PTF_EMBREE_LIBRARY NAMES embree3 REQUIRED)

set(PTF_CORE ${CMAKE_CURRENT_SOURCE_DIR}/core)
set(PTF_CORE_DIR ${PTF_CORE})
include(${PTF_CORE}/sources.cmake)
add_library(extern_ptframes STATIC ${PTF_CORE_SOURCES})
ptf_core_definitions(extern_ptframes)
target_include_directories(extern_ptframes
  PUBLIC ${PTF_CORE}/include
  PRIVATE ${PTF_CORE}/src)
target_include_directories(extern_ptframes SYSTEM PRIVATE
  ${OPENSUBDIV_INCLUDE_DIRS} ${TBB_INCLUDE_DIRS} ${ZLIB_INCLUDE_DIRS})
# The core is tuned at -O3 (its own build); Blender builds Release at -O2, which stops inlining the
# deform kernel's helpers.
target_compile_options(extern_ptframes PRIVATE -O3 -fno-math-errno)
target_link_libraries(extern_ptframes
  ${OPENSUBDIV_LIBRARIES} ${TBB_LIBRARIES} ${PTF_EMBREE_LIBRARY}
  ${ZLIB_LIBRARIES})
