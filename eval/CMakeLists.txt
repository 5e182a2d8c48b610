# eval/: the experiments that reproduce the paper's tables (ALGORITHMS.md §10), the
# Markdown report, plots and pictures. Used by `isostream eval` and tests.
add_library(isostream_eval
  src/accuracy.cpp
  src/experiments.cpp
  src/prediction_floor.cpp
  src/report.cpp
  src/run_all.cpp
  src/streaming.cpp
  src/volume_study.cpp
)
target_include_directories(isostream_eval PUBLIC include)
target_link_libraries(isostream_eval PUBLIC isostream_core isostream_io)
