# eval/: the experiments that reproduce the paper's tables (ALGORITHMS.md §10), the
# Markdown report, plots and pictures. Used by `isostream eval` and tests.
add_library(isostream_eval
  src/accuracy.cpp
  src/experiments.cpp
  src/prediction_floor.cpp
  src/report.cpp
  src/run_all.cpp
  src/streaming.cpp
  src/timeline.cpp
  src/volume_study.cpp
)
target_include_directories(isostream_eval PUBLIC include)
# The timeline section runs the daemon's own surface code (isostream_server)
# on frames from the gateway's own fault model (isostream_gateway_sources).
target_link_libraries(isostream_eval PUBLIC isostream_core isostream_io isostream_server isostream_gateway_sources)
