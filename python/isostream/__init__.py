"""isostream: send sensor frames to isostreamd and follow its live surface.

Pure Python on pyzmq, protobuf and numpy (Debian: python3-zmq,
python3-protobuf, python3-numpy). The wire is docs/PROTOCOL.md's.

    import isostream
    gw = isostream.Gateway(frames=EP, publish=EP, snapshot=EP, gateway_id="py-1")
    gw.send((x0, y0, z0), values)     # float32 (nz, ny, nx); NaN = missing sample
    gw.flush(timeout=10.0)            # every frame acknowledged, or TimeoutError
    sub = isostream.Subscriber(publish=EP, snapshot=EP)
    sub.sync(timeout=10.0)            # snapshot, then deltas, until caught up
    positions, normals, triangles, flags = sub.mesh()
    isostream.Control(snapshot=EP).send(isovalue=0.1)
    isostream.keygen(folder, name)    # NAME.key and NAME.key_secret, as `isostream keygen`
"""
from .control import Control
from .gateway import Gateway, StreamConflict
from .keys import keygen, read_certificate
from .subscriber import Subscriber
from .wire import ProtocolError

__version__ = "0.1.0"
__all__ = ["Gateway", "Subscriber", "Control", "keygen", "read_certificate", "ProtocolError", "StreamConflict"]
