add_executable(ptf_core_tests
  fixtures.cpp
  bfr_reference.cpp
  cage_test.cpp
  limit_surface_test.cpp
  bind_test.cpp
  closest_point_test.cpp
  deformer_test.cpp
  deform_kernel_test.cpp
  frame_test.cpp
  brow_furrow_test.cpp
  bind_io_test.cpp
  mesh_io_test.cpp
  cli_test.cpp
  reliability_test.cpp
  scalar_rules_test.cpp
)
target_link_libraries(ptf_core_tests PRIVATE ptframes::core ptframes::mesh_io OpenSubdiv::osdCPU ZLIB::ZLIB GTest::gtest GTest::gtest_main)
# The rules' test includes the core's internal headers (core/src) next to the public ones.
target_include_directories(ptf_core_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/core/src)
include(GoogleTest)
gtest_discover_tests(ptf_core_tests DISCOVERY_TIMEOUT 60)
target_compile_definitions(ptf_core_tests PRIVATE PTF_BINARY="$<TARGET_FILE:ptf>")
add_dependencies(ptf_core_tests ptf)

# Replaces the global operator new to count allocations, so it is a binary of its own.
add_executable(ptf_core_alloc_tests fixtures.cpp deform_allocation_test.cpp)
target_link_libraries(ptf_core_alloc_tests PRIVATE ptframes::core ptframes::mesh_io GTest::gtest GTest::gtest_main)
target_include_directories(ptf_core_alloc_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
gtest_discover_tests(ptf_core_alloc_tests DISCOVERY_TIMEOUT 60)

# OpenSubdiv's regression shapes, converted at test time from the source package install_deps.sh
# fetched (no copy in this repository), then bound and deformed one by one. One ctest test: the
# shapes are only known once converted. Its report is the table in docs/opensubdiv_shapes.md.
add_executable(ptf_shape_suite_tests fixtures.cpp bfr_reference.cpp shape_suite_test.cpp)
target_link_libraries(ptf_shape_suite_tests PRIVATE ptframes::core ptframes::mesh_io OpenSubdiv::osdCPU GTest::gtest GTest::gtest_main)
target_include_directories(ptf_shape_suite_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
set(PTF_SHAPE_SUITE_DIR ${CMAKE_CURRENT_BINARY_DIR}/opensubdiv_shapes)
add_test(NAME shapes.convert
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/scripts/convert_osd_shapes.py ${PTF_SHAPE_SUITE_DIR})
set_tests_properties(shapes.convert PROPERTIES FIXTURES_SETUP opensubdiv_shapes)
add_test(NAME shapes.opensubdiv_suite COMMAND ptf_shape_suite_tests)
set_tests_properties(shapes.opensubdiv_suite PROPERTIES
  FIXTURES_REQUIRED opensubdiv_shapes TIMEOUT 1800
  ENVIRONMENT "PTF_SHAPE_SUITE_DIR=${PTF_SHAPE_SUITE_DIR};PTF_SHAPE_SUITE_REPORT=${CMAKE_CURRENT_BINARY_DIR}/opensubdiv_shapes.md")
