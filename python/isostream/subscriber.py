"""Subscriber: the live surface as numpy arrays, by docs/PROTOCOL.md's Clone pattern.

A SUB takes the bricks' deltas (subscribed before anything is asked), a
snapshot on a DEALER gives the surface up to a seq, and deltas after it are
applied in order; a gap (a seq skipped, a heartbeat ahead of us), a brick that
cannot be read or a new epoch (the daemon restarted, or a Control changed the
surface) makes it take a new snapshot: a resync. Bricks are held as the
daemon sends them; ``mesh()`` merges them by edge key into one surface.

    sub = isostream.Subscriber(publish="tcp://127.0.0.1:5557", snapshot="tcp://127.0.0.1:5556")
    sub.sync(timeout=10.0)
    positions, normals, triangles, flags = sub.mesh()
"""
import time

import numpy as np
import zmq

from . import isostream_pb2 as pb
from . import wire

ESTIMATORS = {pb.ESTIMATOR_CENTRAL: "central", pb.ESTIMATOR_LSN: "lsn", pb.ESTIMATOR_SPLINE: "spline",
              pb.ESTIMATOR_EDGE_TRILINEAR: "edge-trilinear", pb.ESTIMATOR_AUTO: "auto"}
MISSING = {pb.MISSING_UNSPECIFIED: "hole", pb.MISSING_HOLE: "hole", pb.MISSING_HOLD: "hold",
           pb.MISSING_ESTIMATE: "estimate"}


class _Brick:
    """One brick's mesh, checked: whole triples, counts that agree, indices in range."""
    __slots__ = ("positions", "normals", "indices", "keys", "flags", "nbytes")

    def __init__(self, b):
        if len(b.positions_f32le) % 12 or len(b.indices_u32le) % 12:
            raise ValueError("positions or indices are not whole triples")
        n = len(b.positions_f32le) // 12
        if len(b.normals_f32le) != 12 * n or len(b.keys_u64le) != 8 * n or len(b.vertex_flags) not in (0, n):
            raise ValueError("per-vertex arrays differ in count")
        self.positions = np.frombuffer(b.positions_f32le, dtype="<f4").reshape(n, 3)
        self.normals = np.frombuffer(b.normals_f32le, dtype="<f4").reshape(n, 3)
        self.indices = np.frombuffer(b.indices_u32le, dtype="<u4").reshape(-1, 3)
        self.keys = np.frombuffer(b.keys_u64le, dtype="<u8")
        self.flags = (np.frombuffer(b.vertex_flags, dtype=np.uint8) if b.vertex_flags
                      else np.zeros(n, dtype=np.uint8))
        if self.indices.size and int(self.indices.max()) >= n:
            raise ValueError("a triangle index past the brick's vertices")
        if not (np.isfinite(self.positions).all() and np.isfinite(self.normals).all()):
            raise ValueError("a non-finite position or normal")
        self.nbytes = b.ByteSize()


class Subscriber(wire.Peer):
    """One daemon's surface, kept up to date. Not thread-safe.

    Raises ValueError (the argument named) for bad arguments, TimeoutError
    when ``sync`` cannot catch up within its timeout.
    """

    def __init__(self, publish="tcp://127.0.0.1:5557", snapshot="tcp://127.0.0.1:5556", curve_server=None,
                 curve_key=None, *, rcvhwm=100000, max_bytes=4 << 30):
        self._publish = wire.check_endpoint("publish", publish)
        self._snapshot = wire.check_endpoint("snapshot", snapshot)
        if not isinstance(max_bytes, int) or max_bytes < 1:
            raise ValueError(f"max_bytes: {max_bytes!r} is not a positive integer")
        self._curve = wire.curve_options(curve_server, curve_key)
        self._max_bytes = max_bytes
        super().__init__()
        self._sub = wire.socket(self._ctx, zmq.SUB, self._curve)
        self._sub.rcvhwm = rcvhwm
        for topic in (wire.BRICK_PREFIX, wire.HEARTBEAT_TOPIC, wire.INFO_TOPIC):
            self._sub.setsockopt(zmq.SUBSCRIBE, topic)
        self._sub.connect(self._publish)
        self._info = None
        self._epoch = 0
        self._seq = 0
        self._snapshot_seq = 0  # the seq the last snapshot covered
        self._bricks = {}   # (bx, by, bz) -> _Brick
        self._bytes = 0
        self._old_epochs = []
        self._need_snapshot = True
        self.stats = {"snapshots": 0, "resyncs": 0, "deltas": 0, "deltas_skipped": 0, "gaps": 0, "heartbeats": 0,
                      "epoch_changes": 0}

    # --- the public face ---

    def sync(self, timeout=10.0):
        """Takes a snapshot, then deltas, until a heartbeat of the daemon finds
        this subscriber at the daemon's last seq: the surface held is then the
        daemon's. Raises TimeoutError after ``timeout`` seconds."""
        if not isinstance(timeout, (int, float)) or timeout <= 0:
            raise ValueError(f"timeout: {timeout!r} is not a positive number of seconds")
        deadline = time.monotonic() + timeout
        self._snapshot_now(deadline)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"not caught up with the daemon at {self._publish} within {timeout:g} s "
                                   f"(at seq {self._seq} of epoch {self._epoch})")
            if self._take(min(left, 0.1), deadline, until_heartbeat=True):
                return

    def poll(self, timeout=0.0):
        """Applies the deltas that arrive within ``timeout`` seconds (resyncing
        when needed); returns how many were applied."""
        if not isinstance(timeout, (int, float)) or timeout < 0:
            raise ValueError(f"timeout: {timeout!r} is not a number of seconds >= 0")
        deadline = time.monotonic() + timeout
        if self._need_snapshot:
            self._snapshot_now(deadline + 10.0)
        before = self.stats["deltas"]
        self._take(timeout, deadline + 10.0, until_heartbeat=False)
        return self.stats["deltas"] - before

    def mesh(self):
        """The whole surface held: ``(positions, normals, triangles, flags)``,
        float32 (V, 3), float32 (V, 3), uint32 (T, 3), uint8 (V,). Vertices
        shared by bricks are merged by edge key, in increasing key order;
        triangles follow the bricks in (bz, by, bx) order. flags bit 0: an
        endpoint of the vertex's grid edge was not measured (held or estimated).
        Normals are unit vectors, or zero where the estimator left them undefined."""
        bricks = [self._bricks[k] for k in sorted(self._bricks, key=lambda c: (c[2], c[1], c[0]))]
        if not bricks:
            return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32),
                    np.zeros(0, np.uint8))
        keys = np.concatenate([b.keys for b in bricks])
        unique, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        offsets = np.cumsum([0] + [len(b.keys) for b in bricks[:-1]])
        triangles = np.concatenate([inverse[b.indices.astype(np.int64) + o] for b, o in zip(bricks, offsets)])
        positions = np.concatenate([b.positions for b in bricks])[first]
        normals = np.concatenate([b.normals for b in bricks])[first]
        flags = np.concatenate([b.flags for b in bricks])[first]
        return positions, normals, triangles.astype(np.uint32).reshape(-1, 3), flags

    def bricks(self):
        """The bricks held, as ``{(bx, by, bz): (positions, normals, indices, keys, flags)}``."""
        return {k: (b.positions, b.normals, b.indices, b.keys, b.flags) for k, b in self._bricks.items()}

    def info(self):
        """The grid's settings and where this subscriber stands, as a dict:
        dims, spacing, origin, isovalue, estimator, brick_size, missing,
        estimate_radius, hold_ms, epoch, seq, bricks."""
        if self._info is None:
            raise RuntimeError("info: no snapshot yet (call sync() first)")
        i = self._info
        return {"dims": tuple(i.dims), "spacing": tuple(i.spacing), "origin": tuple(i.origin),
                "isovalue": i.isovalue, "estimator": ESTIMATORS.get(i.estimator, "auto"),
                "brick_size": i.brick_size, "missing": MISSING.get(i.missing, "hole"),
                "estimate_radius": i.estimate_radius, "hold_ms": i.hold_ms, "epoch": self._epoch, "seq": self._seq,
                "bricks": len(self._bricks)}

    # --- internals ---

    def _snapshot_now(self, deadline):
        state = {"info": None, "bricks": {}, "bytes": 0}

        def on_reply(h, _topic, payload):
            if h.kind == pb.KIND_GRID_INFO:  # the first of a snapshot (again, after a retried request)
                state.update(info=pb.GridInfo.FromString(payload), bricks={}, bytes=0)
            elif h.kind == pb.KIND_BRICK and state["info"] is not None:
                b = pb.BrickMesh.FromString(payload)
                if not b.removed:
                    brick = _Brick(b)
                    state["bricks"][(b.bx, b.by, b.bz)] = brick
                    state["bytes"] += brick.nbytes
                    if state["bytes"] > self._max_bytes:
                        raise MemoryError(f"the surface is over max_bytes {self._max_bytes}")
            elif h.kind == pb.KIND_SNAPSHOT_END and state["info"] is not None:
                end = pb.SnapshotEnd.FromString(payload)
                state.update(seq=end.seq, epoch=end.epoch)
                return True
            return False

        wire.request(self._ctx, self._snapshot, self._curve, wire.SNAPSHOT_REQUEST_TOPIC, pb.KIND_SNAPSHOT_REQUEST,
                     pb.SnapshotRequest().SerializeToString(), max(0.1, deadline - time.monotonic()), on_reply)
        if self._epoch and state["epoch"] != self._epoch:
            self.stats["epoch_changes"] += 1
            self._old_epochs = (self._old_epochs + [self._epoch])[-16:]
        if self.stats["snapshots"]:
            self.stats["resyncs"] += 1
        self.stats["snapshots"] += 1
        self._info, self._bricks, self._bytes = state["info"], state["bricks"], state["bytes"]
        self._epoch, self._seq = state["epoch"], state["seq"]
        self._snapshot_seq = self._seq
        self._need_snapshot = False

    def _take(self, wait, deadline, until_heartbeat):
        """Reads the SUB for up to ``wait`` s; True when a heartbeat finds us at the daemon's seq."""
        end = time.monotonic() + wait
        while True:
            left = end - time.monotonic()
            if not self._sub.poll(int(max(0.0, left) * 1000)):
                return False
            while True:
                try:
                    parts = self._sub.recv_multipart(flags=zmq.NOBLOCK)
                except zmq.Again:
                    break
                verdict = self._handle(parts)
                if verdict == "resync":
                    self._snapshot_now(deadline)
                elif verdict == "caught-up" and until_heartbeat:
                    return True
            if time.monotonic() >= end:
                return False

    def _handle(self, parts):
        got = wire.parse(parts)
        if got is None:
            return "skip"
        topic, h, payload = got
        if h.epoch != self._epoch:
            # Epochs only increase: an older one is still draining from the
            # queue; a newer one is a redefined surface.
            if h.epoch < self._epoch or h.epoch in self._old_epochs:
                return "skip"
            return "resync"
        if h.kind == pb.KIND_BRICK:
            if h.seq <= self._seq:
                self.stats["deltas_skipped"] += 1
                return "skip"
            if h.seq != self._seq + 1:
                self.stats["gaps"] += 1
                return "resync"
            try:
                b = pb.BrickMesh.FromString(payload)
                key = (b.bx, b.by, b.bz)
                brick = None if b.removed else _Brick(b)
            except Exception:
                return "resync"  # a brick we cannot read: the snapshot is the way back
            old = self._bricks.pop(key, None)
            self._bytes -= old.nbytes if old else 0
            if brick is not None:
                self._bricks[key] = brick
                self._bytes += brick.nbytes
                if self._bytes > self._max_bytes:
                    raise MemoryError(f"the surface is over max_bytes {self._max_bytes}")
            self._seq = h.seq
            self.stats["deltas"] += 1
            return "applied"
        if h.kind == pb.KIND_HEARTBEAT:
            self.stats["heartbeats"] += 1
            if h.seq > self._seq:
                self.stats["gaps"] += 1
                return "resync"
            # Sent after the snapshot was taken, and nothing it covers is missing.
            return "caught-up" if h.seq >= self._snapshot_seq else "skip"
        return "skip"
