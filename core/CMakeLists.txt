# ptframes core library: binding and Poly Translation Frame deformation, no Blender dependency.
set(PTF_CORE_DIR ${CMAKE_CURRENT_SOURCE_DIR})
include(sources.cmake)
add_library(ptframes_core STATIC ${PTF_CORE_SOURCES})
ptf_core_definitions(ptframes_core)
add_library(ptframes::core ALIAS ptframes_core)
target_include_directories(ptframes_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                         PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_features(ptframes_core PUBLIC cxx_std_17)
# No errno from math: lets sqrt compile to one instruction (ptframes never reads errno from math).
target_compile_options(ptframes_core PRIVATE -Wall -Wextra -Wno-unused-parameter -fno-math-errno)
target_link_libraries(ptframes_core
  PUBLIC TBB::tbb
  PRIVATE OpenSubdiv::osdCPU embree ZLIB::ZLIB)

# OBJ and weight-file reading (ptframes/mesh_io.h), on OpenMesh.
add_library(ptframes_mesh_io STATIC ${PTF_MESH_IO_SOURCES})
add_library(ptframes::mesh_io ALIAS ptframes_mesh_io)
target_include_directories(ptframes_mesh_io PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_options(ptframes_mesh_io PRIVATE -Wall -Wextra -Wno-unused-parameter)
target_link_libraries(ptframes_mesh_io PUBLIC ptframes::core PRIVATE OpenMeshCore)

add_executable(ptf cli/ptf.cpp)
target_link_libraries(ptf PRIVATE ptframes::core ptframes::mesh_io)
target_compile_options(ptf PRIVATE -Wall -Wextra)
if(PTF_WERROR)
  target_compile_options(ptframes_core PRIVATE -Werror)
  target_compile_options(ptframes_mesh_io PRIVATE -Werror)
  target_compile_options(ptf PRIVATE -Werror)
endif()
