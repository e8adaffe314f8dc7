# The core's sources, shared by its own build (core/CMakeLists.txt) and Blender's
# (blender_modifier/extern_ptframes.cmake). Sets PTF_CORE_SOURCES and PTF_MESH_IO_SOURCES from
# PTF_CORE_DIR, gives the
# x86-64-v3 deform kernel its own ISA flags; call ptf_core_definitions(target) afterwards.
set(PTF_CORE_SOURCES
  ${PTF_CORE_DIR}/src/atomic_file.cpp
  ${PTF_CORE_DIR}/src/bind.cpp
  ${PTF_CORE_DIR}/src/bind_io.cpp
  ${PTF_CORE_DIR}/src/bind_table.cpp
  ${PTF_CORE_DIR}/src/cage.cpp
  ${PTF_CORE_DIR}/src/closest_point_index.cpp
  ${PTF_CORE_DIR}/src/control_stencils.cpp
  ${PTF_CORE_DIR}/src/deform_kernel.cpp
  ${PTF_CORE_DIR}/src/deform_kernel_baseline.cpp
  ${PTF_CORE_DIR}/src/deformer.cpp
  ${PTF_CORE_DIR}/src/deformer_layout.cpp
  ${PTF_CORE_DIR}/src/deformer_scalar.cpp
  ${PTF_CORE_DIR}/src/error.cpp
  ${PTF_CORE_DIR}/src/exact_patch.cpp
  ${PTF_CORE_DIR}/src/frame.cpp
  ${PTF_CORE_DIR}/src/limit_projection.cpp
  ${PTF_CORE_DIR}/src/limit_surface.cpp
  ${PTF_CORE_DIR}/src/scalar_rules.cpp
)
# OBJ files and weight files (OpenMesh): the CLI's, the tests' and the benchmarks' own library;
# Blender has its own mesh I/O and does not build it.
set(PTF_MESH_IO_SOURCES ${PTF_CORE_DIR}/src/mesh_io.cpp)
# The kernel's eight-float values only pass between its own internal inline functions: the note
# that they change the ABI without AVX (the baseline build) concerns no caller.
set_source_files_properties(${PTF_CORE_DIR}/src/deform_kernel_baseline.cpp PROPERTIES COMPILE_OPTIONS "-Wno-psabi")
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(PTF_CORE_HAVE_X86_64_V3 ON)
  list(APPEND PTF_CORE_SOURCES ${PTF_CORE_DIR}/src/deform_kernel_x86_64_v3.cpp)
  # Only this file: the rest of the core runs on any x86-64; it is called only when the CPU has
  # AVX2 and FMA (deform_kernel.cpp).
  set_source_files_properties(${PTF_CORE_DIR}/src/deform_kernel_x86_64_v3.cpp
                              PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  # Likewise with AVX-512, called only when the CPU has its F, VL, BW and DQ parts.
  list(APPEND PTF_CORE_SOURCES ${PTF_CORE_DIR}/src/deform_kernel_x86_64_v4.cpp)
  set_source_files_properties(
    ${PTF_CORE_DIR}/src/deform_kernel_x86_64_v4.cpp
    PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-mavx512f;-mavx512vl;-mavx512bw;-mavx512dq")
endif()

function(ptf_core_definitions target)
  if(PTF_CORE_HAVE_X86_64_V3)
    target_compile_definitions(${target} PRIVATE PTF_HAVE_X86_64_V3_KERNEL)
  endif()
endfunction()
