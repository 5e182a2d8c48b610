# Two programs outside the isostream tree, built against an installed SDK:
#   cmake -S examples/cpp -B build-examples -DCMAKE_PREFIX_PATH=/usr  (or the install prefix)
#   cmake --build build-examples
cmake_minimum_required(VERSION 3.25)
project(isostream_examples LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(isostream 0.1 CONFIG REQUIRED)

add_executable(example_gateway gateway.cpp)
target_link_libraries(example_gateway PRIVATE isostream::gateway)
add_executable(example_subscriber subscriber.cpp)
target_link_libraries(example_subscriber PRIVATE isostream::client)
