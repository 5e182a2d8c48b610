cmake_minimum_required(VERSION 3.25)
project(isostream VERSION 0.1.0 LANGUAGES CXX)

# Release (-O3) unless the caller chose otherwise. The "asan" build type is
# Debug-level optimisation plus AddressSanitizer and UndefinedBehaviorSanitizer.
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
set(CMAKE_CXX_FLAGS_ASAN "-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined")
set(CMAKE_EXE_LINKER_FLAGS_ASAN "-fsanitize=address,undefined")
set(CMAKE_SHARED_LINKER_FLAGS_ASAN "-fsanitize=address,undefined")
# The "fuzz" build type (clang): libFuzzer coverage plus ASan + UBSan.
set(CMAKE_CXX_FLAGS_FUZZ "-O1 -g -fno-omit-frame-pointer -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined")
set(CMAKE_EXE_LINKER_FLAGS_FUZZ "-fsanitize=address,undefined")

add_compile_options(-Wall -Wextra -Wpedantic)

option(ISOSTREAM_BUILD_TESTS "Build the GoogleTest suite" ON)
option(ISOSTREAM_BUILD_BENCH "Build bench/ (Google Benchmark; VTK baseline when found)" ON)
option(ISOSTREAM_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; see tests/fuzz/run.sh)" OFF)

include(GNUInstallDirs)
find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED)  # Beast and Asio (daemon HTTP, dashboard), header-only
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)

add_subdirectory(core)
add_subdirectory(io)
add_subdirectory(proto)
add_subdirectory(http)
add_subdirectory(eval)
add_subdirectory(server)
add_subdirectory(bus)
add_subdirectory(cluster)
add_subdirectory(gateway)
add_subdirectory(subscriber)
add_subdirectory(dashboard)
add_subdirectory(cli)
include(cmake/Install.cmake)    # cmake --install: programs, the SDK, its CMake package
include(cmake/Packaging.cmake)  # cpack: the Debian packages
if(ISOSTREAM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(ISOSTREAM_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(ISOSTREAM_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
