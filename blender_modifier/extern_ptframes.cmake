# ptframes core inside Blender's build: installed by scripts/build_blender.sh as
# extern/ptframes/CMakeLists.txt, with the core sources copied next to it (extern/ptframes/core).
# Blender already found OpenSubdiv, TBB and zlib; Embree and OpenMesh come from Debian.
find_library(PTF_EMBREE_LIBRARY NAMES embree3 REQUIRED)
find_library(PTF_OPENMESH_LIBRARY NAMES OpenMeshCore REQUIRED)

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
  ${OPENSUBDIV_LIBRARIES} ${TBB_LIBRARIES} ${PTF_EMBREE_LIBRARY} ${PTF_OPENMESH_LIBRARY}
  ${ZLIB_LIBRARIES})

# A cold build of Blender must fit in CI's time limit on two cores. Blender's evaluation path
# (what a rig runs every frame and what the side-by-side benchmark times: blenkernel, blenlib,
# bmesh, depsgraph, modifiers, geometry, functions, draw) keeps Release's -O2; the directories
# that dominate compile time but not a frame — editors, the generated RNA, nodes, the Python API,
# the window manager, file I/O — are compiled at -O1, which compiles about 30 % faster (measured
# on their heaviest files). PTF_BLENDER_OPTIMIZE=full (scripts/build_blender.sh) builds all at -O2.
set(PTF_O1_DIRECTORIES "" CACHE STRING
  "Blender source directories (relative to source/blender) whose targets compile at -O1")
function(ptf_targets_under directory out_var)
  get_property(targets DIRECTORY ${directory} PROPERTY BUILDSYSTEM_TARGETS)
  get_property(children DIRECTORY ${directory} PROPERTY SUBDIRECTORIES)
  foreach(child ${children})
    ptf_targets_under(${child} child_targets)
    list(APPEND targets ${child_targets})
  endforeach()
  set(${out_var} ${targets} PARENT_SCOPE)
endfunction()
function(ptf_compile_directories_at_o1)
  set(count 0)
  foreach(directory ${PTF_O1_DIRECTORIES})
    set(path ${CMAKE_SOURCE_DIR}/source/blender/${directory})
    if(NOT IS_DIRECTORY ${path})
      message(FATAL_ERROR "PTF_O1_DIRECTORIES: no directory source/blender/${directory}")
    endif()
    ptf_targets_under(${path} targets)
    foreach(target ${targets})
      get_target_property(type ${target} TYPE)
      if(type MATCHES "^(STATIC_LIBRARY|OBJECT_LIBRARY|EXECUTABLE|SHARED_LIBRARY|MODULE_LIBRARY)$")
        # After CMAKE_<LANG>_FLAGS_RELEASE's -O2 on the command line: the last -O wins.
        set_property(TARGET ${target} APPEND PROPERTY COMPILE_OPTIONS -O1)
        math(EXPR count "${count} + 1")
      endif()
    endforeach()
  endforeach()
  message(STATUS "ptframes: ${count} targets in ${PTF_O1_DIRECTORIES} compile at -O1")
endfunction()
if(PTF_O1_DIRECTORIES)
  # Deferred to the end of the top-level directory: source/blender is configured after extern/.
  cmake_language(DEFER DIRECTORY ${CMAKE_SOURCE_DIR} CALL ptf_compile_directories_at_o1)
endif()
