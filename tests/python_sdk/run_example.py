"""Runs examples/python/plot_surface.py against a daemon with a built-in field and
checks it drew the surface, and that docs/PYTHON.md shows the same code.
argv: ISOSTREAMD EXAMPLE WORKDIR PYTHON_MD."""
import os
import shutil
import subprocess
import sys
import tempfile

isostreamd, example, work, doc = sys.argv[1:5]
with open(example) as f:
    code = f.read().split('"""', 2)[2].lstrip("\n")
with open(doc) as f:
    assert "```python\n" + code + "```\n" in f.read(), f"{doc} does not show {example} as it is"
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
# ipc paths are limited to 107 bytes, and a build folder can be deep: sockets get a short folder
sockets = tempfile.mkdtemp(prefix="isoplot")
pub, snap = f"ipc://{sockets}/p", f"ipc://{sockets}/s"
daemon = subprocess.Popen([isostreamd, "--field", "six-peaks", "--n", "40", "--frames", f"ipc://{sockets}/f", "--publish",
                           pub, "--snapshot", snap, "--metrics", "", "--log-level", "warn"])
try:
    png = os.path.join(work, "surface.png")
    run = subprocess.run([sys.executable, example, pub, snap, png], capture_output=True, text=True, timeout=90)
    assert run.returncode == 0, run.stderr
    import matplotlib.image
    import numpy as np
    pixels = matplotlib.image.imread(png)[:, :, :3].reshape(-1, 3)
    # The shaded surface: many colours (axes, grid and title alone have a handful of greys).
    shades = len(np.unique((pixels * 255).astype(np.uint8), axis=0))
    assert shades > 2000, f"{shades} colours in {png}: no shaded surface drawn"
    print(f"ok: {png}, {shades} colours")
finally:
    daemon.terminate()
    daemon.wait(10)
    shutil.rmtree(sockets, ignore_errors=True)
