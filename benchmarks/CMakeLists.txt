add_executable(ptf_core_benchmark core_benchmark.cpp)
target_link_libraries(ptf_core_benchmark PRIVATE ptframes::core ptframes::mesh_io benchmark::benchmark TBB::tbb)

# The real-shaped cages (scripts/benchmark_cages.py: a body cage, Blender's UV sphere, OpenSubdiv's
# car and pawn), written at build time next to the benchmark; PTF_BENCHMARK_CAGES overrides.
set(PTF_BENCHMARK_CAGES_DIR ${CMAKE_BINARY_DIR}/benchmark_cages)
add_custom_command(
  OUTPUT ${PTF_BENCHMARK_CAGES_DIR}/body.obj
  COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_SOURCE_DIR}/scripts
          ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/scripts/benchmark_cages.py ${PTF_BENCHMARK_CAGES_DIR}
  DEPENDS ${CMAKE_SOURCE_DIR}/scripts/benchmark_cages.py ${CMAKE_SOURCE_DIR}/scripts/ptframes_tools/cages.py
          ${CMAKE_SOURCE_DIR}/scripts/ptframes_tools/osd_shapes.py
  COMMENT "Writing the benchmark cages")
add_custom_target(ptf_benchmark_cages ALL DEPENDS ${PTF_BENCHMARK_CAGES_DIR}/body.obj)
add_dependencies(ptf_core_benchmark ptf_benchmark_cages)
target_compile_definitions(ptf_core_benchmark PRIVATE
  PTF_DEFAULT_BENCHMARK_CAGES="${PTF_BENCHMARK_CAGES_DIR}")
