# http/: the HTTP server and probe client every program's HTTP side uses
# (the daemon's /metrics and probes, the dashboard's page and WebSocket).
add_library(isostream_http src/server.cpp)
target_include_directories(isostream_http PUBLIC include)
target_link_libraries(isostream_http PUBLIC Boost::headers Threads::Threads)
