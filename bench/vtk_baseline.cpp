// vtk_baseline.cpp
#include "vtk_baseline.hpp"

#ifdef ISOSTREAM_HAVE_VTK
#include <vtkFlyingEdges3D.h>
#include <vtkFloatArray.h>
#include <vtkImageData.h>
#include <vtkPointData.h>
#include <vtkPolyData.h>
#include <vtkSMPTools.h>
#include <vtkSmartPointer.h>
#endif

#include <cstring>
#include <stdexcept>

namespace isostream::bench {

#ifdef ISOSTREAM_HAVE_VTK
struct VtkFlyingEdges::Impl {
  vtkSmartPointer<vtkImageData> image;
  vtkSmartPointer<vtkFlyingEdges3D> filter;
};

bool vtk_available() { return true; }
void vtk_set_threads(int threads) { vtkSMPTools::Initialize(threads); }

VtkFlyingEdges::VtkFlyingEdges(const Grid& g) : impl_(std::make_unique<Impl>()) {
  impl_->image = vtkSmartPointer<vtkImageData>::New();
  impl_->image->SetDimensions(g.dims[0], g.dims[1], g.dims[2]);
  impl_->image->SetSpacing(g.spacing[0], g.spacing[1], g.spacing[2]);
  impl_->image->SetOrigin(g.origin[0], g.origin[1], g.origin[2]);
  auto scalars = vtkSmartPointer<vtkFloatArray>::New();
  scalars->SetNumberOfTuples(vtkIdType(g.size()));
  std::memcpy(scalars->GetPointer(0), g.values.data(), g.size() * sizeof(float));
  impl_->image->GetPointData()->SetScalars(scalars);
}

VtkFlyingEdges::~VtkFlyingEdges() = default;

std::size_t VtkFlyingEdges::run(float iso, bool fresh) {
  if (fresh || !impl_->filter) {
    impl_->filter = vtkSmartPointer<vtkFlyingEdges3D>::New();
    impl_->filter->SetInputData(impl_->image);
    impl_->filter->ComputeNormalsOn();
    impl_->filter->ComputeGradientsOff();
    impl_->filter->ComputeScalarsOff();
  }
  impl_->filter->SetValue(0, iso);
  impl_->filter->Modified();
  impl_->filter->Update();
  return std::size_t(impl_->filter->GetOutput()->GetNumberOfPolys());
}
#else
struct VtkFlyingEdges::Impl {};
bool vtk_available() { return false; }
void vtk_set_threads(int) {}
VtkFlyingEdges::VtkFlyingEdges(const Grid&) {}
VtkFlyingEdges::~VtkFlyingEdges() = default;
std::size_t VtkFlyingEdges::run(float, bool) { throw std::runtime_error("built without VTK"); }
#endif

}  // namespace isostream::bench
