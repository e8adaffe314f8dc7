# libFuzzer targets (Clang only): configure with -DPTF_FUZZ=ON -DCMAKE_CXX_COMPILER=clang++.
foreach(target fuzz_bind_data fuzz_obj_reader fuzz_affector)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE ptframes::core ptframes::mesh_io ZLIB::ZLIB TBB::tbb)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
