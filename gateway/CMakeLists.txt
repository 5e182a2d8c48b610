# gateway/: what a sensor gateway needs: frame sources and fault models
# (frame_source.hpp), the acknowledged link to the daemon (gateway_link.hpp)
# and frame recordings (recording.hpp). Does not depend on the subscriber.
add_library(isostream_gateway
  src/frame_source.cpp
  src/gateway_link.cpp
  src/recording.cpp
)
target_include_directories(isostream_gateway PUBLIC include)
target_link_libraries(isostream_gateway PUBLIC isostream_proto isostream_io)
