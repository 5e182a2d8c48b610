// vtk_baseline.hpp: the peer we measure against, behind a narrow interface so
// only vtk_baseline.cpp includes VTK headers.
#pragma once
#include <cstddef>
#include <memory>

#include "isostream/grid.hpp"

namespace isostream::bench {

bool vtk_available();
void vtk_set_threads(int threads);  // once per process (TBB)

// vtkFlyingEdges3D with ComputeNormals on. `fresh`: a new filter (and so
// new output arrays) every run; otherwise the filter and its output persist.
class VtkFlyingEdges {
 public:
  explicit VtkFlyingEdges(const Grid& g);
  ~VtkFlyingEdges();
  std::size_t run(float iso, bool fresh);  // returns the triangle count

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace isostream::bench
