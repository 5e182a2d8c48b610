"""Plots a running daemon's live surface with matplotlib (docs/PYTHON.md).

    python3 plot_surface.py [PUBLISH SNAPSHOT [OUT.png]]

Without OUT.png it opens a window and redraws every second.
"""
import sys

import matplotlib
if len(sys.argv) > 3:
    matplotlib.use("Agg")  # a file, no window
import matplotlib.pyplot as plt

import isostream

publish, snapshot = (sys.argv[1:3] if len(sys.argv) > 2 else ("tcp://127.0.0.1:5557", "tcp://127.0.0.1:5556"))
sub = isostream.Subscriber(publish=publish, snapshot=snapshot)
sub.sync(timeout=10.0)
ax = plt.figure(figsize=(7, 6)).add_subplot(projection="3d")
while True:
    positions, normals, triangles, flags = sub.mesh()
    shade = 0.35 + 0.65 * abs(normals @ [0.4, 0.5, 0.77])   # headlight-ish Lambert term per vertex
    colors = plt.cm.viridis(shade[triangles].mean(axis=1))
    colors[(flags[triangles] & 1).any(axis=1)] = (0.9, 0.4, 0.2, 1.0)  # a sample estimated: orange
    ax.clear()
    if len(triangles):
        ax.plot_trisurf(*positions.T, triangles=triangles, linewidth=0).set_facecolors(colors)
    info = sub.info()
    ax.set_title(f"iso {info['isovalue']:g}, {len(triangles)} triangles, epoch {info['epoch']}")
    if len(sys.argv) > 3:
        plt.savefig(sys.argv[3], dpi=80)
        break
    plt.pause(1.0)
    sub.poll(0.0)
sub.close()
