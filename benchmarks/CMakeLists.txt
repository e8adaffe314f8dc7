add_executable(ptf_core_benchmark core_benchmark.cpp)
target_link_libraries(ptf_core_benchmark PRIVATE ptframes::core benchmark::benchmark TBB::tbb)
