add_executable(ptf_core_tests
  fixtures.cpp
  cage_test.cpp
  limit_surface_test.cpp
  bind_test.cpp
  deformer_test.cpp
  deform_kernel_test.cpp
  frame_test.cpp
  brow_furrow_test.cpp
  bind_io_test.cpp
  mesh_io_test.cpp
  cli_test.cpp
  reliability_test.cpp
)
target_link_libraries(ptf_core_tests PRIVATE ptframes::core OpenSubdiv::osdCPU ZLIB::ZLIB GTest::gtest GTest::gtest_main)
target_include_directories(ptf_core_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
include(GoogleTest)
gtest_discover_tests(ptf_core_tests DISCOVERY_TIMEOUT 60)
target_compile_definitions(ptf_core_tests PRIVATE PTF_BINARY="$<TARGET_FILE:ptf>")
add_dependencies(ptf_core_tests ptf)

# Replaces the global operator new to count allocations, so it is a binary of its own.
add_executable(ptf_core_alloc_tests fixtures.cpp deform_allocation_test.cpp)
target_link_libraries(ptf_core_alloc_tests PRIVATE ptframes::core GTest::gtest GTest::gtest_main)
target_include_directories(ptf_core_alloc_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
gtest_discover_tests(ptf_core_alloc_tests DISCOVERY_TIMEOUT 60)
