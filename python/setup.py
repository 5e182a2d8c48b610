# The isostream Python package: `pip install ./python` (offline: its
# dependencies are Debian's python3-zmq, python3-protobuf and python3-numpy,
# seen from a venv made with --system-site-packages). No pyproject.toml on
# purpose: pip would then fetch setuptools into an isolated build
# environment, which an offline machine cannot.
from setuptools import setup

setup(
    name="isostream",
    version="0.1.0",
    description="Gateways and subscribers for isostreamd: sensor frames in, the live isosurface out",
    packages=["isostream"],
    python_requires=">=3.9",
    install_requires=["pyzmq>=20", "protobuf>=3.12", "numpy>=1.19"],
)
