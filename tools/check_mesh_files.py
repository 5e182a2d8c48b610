#!/usr/bin/python3
"""Loads PLY and GLB files with VTK's readers (a standard reader, not ours) and
prints vertex and triangle counts, so they can be compared with the counts
`isostream extract` printed. Needs Debian's python3-vtk9.

    tools/check_mesh_files.py FILE.ply [FILE.glb ...]
"""
import sys

import vtk


def counts(path):
    if path.endswith(".ply"):
        reader = vtk.vtkPLYReader()
    elif path.endswith(".glb") or path.endswith(".gltf"):
        reader = vtk.vtkGLTFReader()
    else:
        raise SystemExit(f"{path}: unknown mesh type")
    reader.SetFileName(path)
    reader.Update()
    out = reader.GetOutput()
    if out.IsA("vtkMultiBlockDataSet"):
        it = out.NewIterator()
        it.InitTraversal()
        points = cells = 0
        while not it.IsDoneWithTraversal():
            block = it.GetCurrentDataObject()
            points += block.GetNumberOfPoints()
            cells += block.GetNumberOfCells()
            it.GoToNextItem()
        return points, cells
    normals = out.GetPointData().GetNormals()
    if out.GetNumberOfPoints() and normals is None:
        raise SystemExit(f"{path}: no normals")
    return out.GetNumberOfPoints(), out.GetNumberOfPolys()


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    for path in sys.argv[1:]:
        points, cells = counts(path)
        print(f"{path}: vertices {points} triangles {cells}")


if __name__ == "__main__":
    main()
