# libFuzzer targets (clang only; configured by tests/fuzz/run.sh with
# -DISOSTREAM_FUZZ=ON -DCMAKE_BUILD_TYPE=fuzz). Every library they link is
# built with coverage instrumentation and ASan + UBSan (CMAKE_CXX_FLAGS_FUZZ).
foreach(t fuzz_frame_decoder fuzz_wire_decoders fuzz_volume_reader fuzz_config_file fuzz_certificate fuzz_extraction)
  add_executable(${t} ${t}.cpp)
  target_link_options(${t} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
# The decoder alone (it is one self-contained file), not the whole server
# library: CI builds this tree on every run.
target_sources(fuzz_frame_decoder PRIVATE ${PROJECT_SOURCE_DIR}/server/src/frame_decoder.cpp)
target_include_directories(fuzz_frame_decoder PRIVATE ${PROJECT_SOURCE_DIR}/server/include)
target_link_libraries(fuzz_frame_decoder PRIVATE isostream_proto)
target_link_libraries(fuzz_wire_decoders PRIVATE isostream_proto)
target_link_libraries(fuzz_volume_reader PRIVATE isostream_io)
target_link_libraries(fuzz_config_file PRIVATE isostream_cli)
target_link_libraries(fuzz_certificate PRIVATE isostream_proto)
target_link_libraries(fuzz_extraction PRIVATE isostream_core)
add_executable(make_seeds make_seeds.cpp)
target_link_libraries(make_seeds PRIVATE isostream_proto isostream_io ZLIB::ZLIB)
target_include_directories(make_seeds PRIVATE ${PROJECT_SOURCE_DIR}/tests)
