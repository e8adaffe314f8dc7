cmake_minimum_required(VERSION 3.20)
project(ptframes VERSION 0.1.0 LANGUAGES CXX)

# The core must stay valid C++17: the Blender modifier (C++17) includes its headers.
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(PTF_BUILD_TESTS "Build the GoogleTest suite" ON)
option(PTF_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(PTF_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(PTF_WERROR "Treat the core's and the CLI's compiler warnings as errors (CI builds with it)" OFF)
set(PTF_BLENDER "" CACHE FILEPATH
    "Patched Blender (scripts/build_blender.sh) that runs tests/blender; empty: those tests are not registered")

option(PTF_FUZZ "Build the libFuzzer targets in tests/fuzz (needs Clang; implies the sanitizers)" OFF)

if(PTF_SANITIZE OR PTF_FUZZ)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
if(PTF_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "PTF_FUZZ needs Clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
find_package(OpenSubdivCPU REQUIRED)      # cmake/FindOpenSubdivCPU.cmake: Debian's config file is broken
find_package(OpenMesh REQUIRED)           # no version file in Debian's package
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(ZLIB REQUIRED)               # crc32 for the bind-data checksum
# One Python for every script the build and the tests run (benchmark cages, shape conversion,
# tests/scripts, which import numpy): the system's first, so a virtualenv or pyenv shim without
# numpy first on PATH does not fail them at run time.
set(Python3_FIND_VIRTUALENV STANDARD)
set(Python3_FIND_STRATEGY LOCATION)
if(NOT Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python3 COMPONENTS Interpreter NumPy)
if(NOT Python3_NumPy_FOUND)
  message(FATAL_ERROR "tests/scripts need Python 3 with numpy: install python3-numpy "
                      "(scripts/install_deps.sh does), or pass -DPython3_EXECUTABLE=<a python with numpy>")
endif()

add_subdirectory(core)

if(PTF_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(PTF_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  # The regression check's image I/O and metric are OpenImageIO's (tests/scripts import it).
  execute_process(COMMAND ${Python3_EXECUTABLE} -c "import OpenImageIO"
                  RESULT_VARIABLE ptf_no_oiio OUTPUT_QUIET ERROR_QUIET)
  if(ptf_no_oiio)
    message(FATAL_ERROR "tests/scripts need OpenImageIO's Python module in ${Python3_EXECUTABLE}: "
                        "install python3-openimageio (scripts/install_deps.sh does)")
  endif()
  add_subdirectory(tests)
endif()
if(PTF_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(benchmarks)
endif()
