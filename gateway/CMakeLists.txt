# gateway/: what a sensor gateway needs. isostream_gateway is the
# acknowledged link to the daemon (gateway_link.hpp), all an SDK user needs
# (installed as isostream::gateway); isostream_gateway_sources adds the
# simulated frame sources and fault models (frame_source.hpp) and frame
# recordings (recording.hpp) that `isostream gateway` uses. Does not depend
# on the subscriber.
add_library(isostream_gateway src/gateway_link.cpp)
target_include_directories(isostream_gateway PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                                 $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(isostream_gateway PUBLIC isostream_proto)
set_target_properties(isostream_gateway PROPERTIES EXPORT_NAME gateway)
add_library(isostream_gateway_sources src/frame_source.cpp src/recording.cpp)
target_link_libraries(isostream_gateway_sources PUBLIC isostream_gateway isostream_io)
