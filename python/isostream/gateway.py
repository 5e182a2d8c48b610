"""Gateway: frames of samples into isostreamd, each applied exactly once.

The rules are docs/PROTOCOL.md's "Gateways" and "Acknowledgements", as the C++
``isostream gateway`` follows them: the first send asks the daemon where the
stream ``(gateway_id, array_id)`` stands and continues after the last frame it
applied; every frame is kept until an ``Ack`` covers it (at most
``max_unacked`` frames and ``max_unacked_bytes`` bytes, then ``send`` waits:
backpressure); when acks stop advancing for ``resend_after`` seconds, or the
daemon reports a gap, every frame not acknowledged is sent again in order
(the daemon applies only the next one of the stream, so nothing is applied
twice); when the daemon has forgotten the stream (it restarted without a
state directory, or the stream expired) the oldest frame waiting re-opens it.
Every frame carries this gateway's random ``sender`` id: an ack naming
another sender is a second live gateway using this ``gateway_id``; it
acknowledges none of our frames, and when the daemon keeps refusing ours
(reason ``shared``) for ``shared_timeout`` seconds, ``send``/``flush`` raise
``isostream.StreamConflict``.

    gw = isostream.Gateway(frames="tcp://127.0.0.1:5558", publish="tcp://127.0.0.1:5557",
                           snapshot="tcp://127.0.0.1:5556", gateway_id="py-1")
    gw.send((0, 0, 0), values)    # float32 (nz, ny, nx); NaN = a missing sample
    gw.flush(timeout=10.0)
    gw.close()
"""
import collections
import secrets
import time

import numpy as np
import zmq

from . import isostream_pb2 as pb
from . import wire

_Pending = collections.namedtuple("_Pending", "seq payload in_order")


class StreamConflict(RuntimeError):
    """Another live gateway sends with this gateway_id and array_id: the daemon refuses our frames."""


class Gateway(wire.Peer):
    """One gateway stream. Not thread-safe: one thread sends and flushes.

    ``close()`` drops the frames not yet acknowledged: ``flush()`` first.
    Raises ValueError (the argument named) for bad arguments; ``send`` and
    ``flush`` raise TimeoutError when the daemon acknowledges nothing for
    ``ack_timeout`` seconds (send) or within the flush's timeout, and the
    first send raises TimeoutError when the daemon does not answer within
    ``connect_timeout``.
    """

    def __init__(self, frames="tcp://127.0.0.1:5558", publish="tcp://127.0.0.1:5557",
                 snapshot="tcp://127.0.0.1:5556", gateway_id="py-1", array_id=0, curve_server=None, curve_key=None,
                 *, max_unacked=10000, max_unacked_bytes=256 << 20, resend_after=1.0, ack_timeout=30.0,
                 connect_timeout=5.0, max_frame_bytes=64 << 20, shared_timeout=10.0):
        self._frames = wire.check_endpoint("frames", frames)
        self._publish = wire.check_endpoint("publish", publish)
        self._snapshot = wire.check_endpoint("snapshot", snapshot)
        self.gateway_id = wire.check_identity("gateway_id", gateway_id)
        if not isinstance(array_id, (int, np.integer)) or isinstance(array_id, bool) or not 0 <= array_id < 2**32:
            raise ValueError(f"array_id: {array_id!r} is not an integer in [0, 2^32)")
        self.array_id = int(array_id)
        for name, v in (("max_unacked", max_unacked), ("max_unacked_bytes", max_unacked_bytes),
                        ("max_frame_bytes", max_frame_bytes)):
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: {v!r} is not a positive integer")
        for name, v in (("resend_after", resend_after), ("ack_timeout", ack_timeout),
                        ("connect_timeout", connect_timeout), ("shared_timeout", shared_timeout)):
            if not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"{name}: {v!r} is not a positive number of seconds")
        self._curve = wire.curve_options(curve_server, curve_key)
        self._max_unacked, self._max_unacked_bytes = max_unacked, max_unacked_bytes
        self._max_frame_bytes = max_frame_bytes
        self._resend_after, self._ack_timeout, self._connect_timeout = resend_after, ack_timeout, connect_timeout
        self._shared_timeout = shared_timeout
        self.sender = 0
        while self.sender == 0:
            self.sender = secrets.randbits(64)
        self._shared_since = None  # first refusal of ours as "shared" since the last progress
        self._foreign_applied = 0  # frames_applied of the last ack naming another sender, since our progress
        self._topic = b"F/" + self.gateway_id.encode()
        self._ack_topic = b"A/" + self.gateway_id.encode()

        super().__init__()
        # immediate: frames wait here (where a resend reaches them) until a
        # connection is up, not in libzmq's queue.
        self._push = wire.socket(self._ctx, zmq.PUSH, self._curve)
        self._push.immediate = 1
        self._push.sndhwm = 1000
        self._push.connect(self._frames)
        self._sub = wire.socket(self._ctx, zmq.SUB, self._curve)
        self._sub.setsockopt(zmq.SUBSCRIBE, self._ack_topic)
        self._sub.connect(self._publish)

        self._opened = False
        self._next_seq = 1
        self._pending = collections.deque()  # _Pending, oldest first
        self._pending_bytes = 0
        self._next_send = 0                  # index of the first pending frame not sent since the last (re)send
        self._acked = 0
        self._progress = self._last_resend = time.monotonic()
        self._gap = False
        self._resent_since_progress = False
        self.stats = {"sent": 0, "resent": 0, "resend_rounds": 0, "acks": 0, "reopens": 0, "backpressure_waits": 0,
                      "daemon_applied": 0, "foreign_acks": 0}

    # --- the public face ---

    @property
    def acked_seq(self):
        """The last frame_seq the daemon acknowledged (applied, and committed when it has a state directory)."""
        return self._acked

    @property
    def unacked(self):
        """Frames sent and not yet acknowledged."""
        return len(self._pending)

    def send(self, origin, values):
        """Sends the samples of the box at grid point ``origin`` = (x0, y0, z0)
        whose values are ``values``, a float32 array (nz, ny, nx) (converted
        if it is another real type); NaN or infinite values are missing
        samples. Returns the frame's frame_seq."""
        try:
            x0, y0, z0 = (int(c) for c in origin)
            if any(c != o for c, o in zip((x0, y0, z0), origin)):
                raise TypeError
        except (TypeError, ValueError):
            raise ValueError(f"origin: {origin!r} is not three integers (x0, y0, z0)") from None
        if min(x0, y0, z0) < 0 or max(x0, y0, z0) >= 2**30:
            raise ValueError(f"origin: {origin!r} has a coordinate outside [0, 2^30)")
        try:
            v = np.asarray(values)
        except Exception as e:
            raise ValueError(f"values: not an array: {e}") from None
        if v.ndim != 3 or 0 in v.shape:
            raise ValueError(f"values: shape {v.shape}: a non-empty (nz, ny, nx) array is needed")
        if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
            raise ValueError(f"values: dtype {v.dtype} is not a real number type")
        v = np.ascontiguousarray(v, dtype="<f4")
        nz, ny, nx = v.shape
        finite = np.isfinite(v)
        dense = pb.DenseSamples(values_f32le=v.tobytes())
        if not finite.all():
            dense.valid_bits = np.packbits(finite.ravel(), bitorder="little").tobytes()
        self._open()
        frame = pb.SensorFrame(gateway_id=self.gateway_id, array_id=self.array_id, frame_seq=self._next_seq,
                               capture_unix_ns=time.time_ns(), in_order=True, dense=dense, sender=self.sender,
                               box=pb.Box(x0=x0, y0=y0, z0=z0, nx=nx, ny=ny, nz=nz))
        payload = frame.SerializeToString()
        if len(payload) > self._max_frame_bytes:
            raise ValueError(f"values: the frame is {len(payload)} bytes, over max_frame_bytes "
                             f"{self._max_frame_bytes}: send smaller boxes")
        if self._full(len(payload)):
            self.stats["backpressure_waits"] += 1
            while self._full(len(payload)):
                self._pump(0.01)
        if not self._pending:
            self._progress = time.monotonic()  # the ack clock starts with the first frame waiting
        self._pending.append(_Pending(self._next_seq, payload, True))
        self._pending_bytes += len(payload)
        self._next_seq += 1
        self.stats["sent"] += 1
        self._pump(0)
        return frame.frame_seq

    def flush(self, timeout=10.0):
        """Returns when every frame sent is acknowledged; raises TimeoutError
        after ``timeout`` seconds with frames still waiting."""
        if not isinstance(timeout, (int, float)) or timeout < 0:
            raise ValueError(f"timeout: {timeout!r} is not a number of seconds >= 0")
        deadline = time.monotonic() + timeout
        while self._pending:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{len(self._pending)} frames not acknowledged within {timeout:g} s "
                                   f"(last acknowledged frame_seq {self._acked})")
            self._pump(min(left, 0.02))

    # --- internals ---

    def _full(self, adding):
        return self._pending and (len(self._pending) >= self._max_unacked or
                                  self._pending_bytes + adding > self._max_unacked_bytes)

    def _open(self):
        """Asks the daemon where the stream stands: the next frame_seq is one past it."""
        if self._opened:
            return
        answer = []

        def on_reply(h, _topic, payload):
            if h.kind != pb.KIND_ACK:
                return False
            answer.append(pb.Ack.FromString(payload))
            return True

        q = pb.StreamQuery(gateway_id=self.gateway_id, array_id=self.array_id).SerializeToString()
        wire.request(self._ctx, self._snapshot, self._curve, wire.STREAM_QUERY_TOPIC, pb.KIND_STREAM_QUERY, q,
                     self._connect_timeout, on_reply)
        self._acked = answer[0].durable_frame_seq
        self.stats["daemon_applied"] = answer[0].frames_applied
        self._next_seq = self._acked + 1
        self._progress = time.monotonic()
        self._opened = True

    def _pump(self, wait):
        self._send_due()
        self._take_acks(wait)
        self._check_progress()

    def _send_due(self):
        header = wire.header(pb.KIND_FRAME)
        while self._next_send < len(self._pending):
            try:
                self._push.send_multipart([self._topic, header, self._pending[self._next_send].payload],
                                          flags=zmq.NOBLOCK)
            except zmq.Again:
                return  # not connected, or full: it goes out on a later pump
            self._next_send += 1

    def _take_acks(self, wait):
        if not self._sub.poll(int(max(0.0, wait) * 1000)):
            return
        while True:
            try:
                parts = self._sub.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                return
            got = wire.parse(parts)
            if got is None or got[0] != self._ack_topic or got[1].kind != pb.KIND_ACK:
                continue
            try:
                a = pb.Ack.FromString(got[2])
            except Exception:
                continue
            if a.gateway_id != self.gateway_id or a.array_id != self.array_id:
                continue  # A/gw1 also selects A/gw10
            if a.sender not in (0, self.sender):
                # Another sender's progress, not ours.
                self.stats["foreign_acks"] += 1
                self._foreign_applied = a.frames_applied
                if a.shared and self._pending and self._shared_since is None:
                    self._shared_since = time.monotonic()
                continue
            self.stats["acks"] += 1
            self.stats["daemon_applied"] = max(self.stats["daemon_applied"], a.frames_applied)
            if a.gap:
                self._gap = True
            # Acknowledged below what it once acknowledged: the daemon no longer
            # knows the stream; the oldest frame waiting re-opens it.
            if a.gap and a.durable_frame_seq < self._acked and self._pending:
                self._reopen()
            # Ours again after another sender's acks: seqs acknowledged beyond
            # the frames applied since were the other sender's, not ours.
            claimed = a.durable_frame_seq - self._acked
            if (self._foreign_applied and claimed > 0 and a.frames_applied >= self._foreign_applied
                    and a.frames_applied - self._foreign_applied < claimed):
                raise StreamConflict(f"gateway_id {self.gateway_id!r} array {self.array_id} was sent by another "
                                     f"gateway meanwhile: frames {self._acked + 1}..{a.durable_frame_seq} are "
                                     f"acknowledged, but {claimed - (a.frames_applied - self._foreign_applied)} of "
                                     f"them were the other gateway's; give every gateway its own id")
            if a.durable_frame_seq > self._acked:
                self._foreign_applied = 0
                self._acked = a.durable_frame_seq
                self._progress = time.monotonic()
                self._shared_since = None
                self._resent_since_progress = False
                while self._pending and self._pending[0].seq <= self._acked:
                    self._pending_bytes -= len(self._pending.popleft().payload)
                    if self._next_send > 0:
                        self._next_send -= 1

    def _reopen(self):
        first = self._pending[0]
        if not first.in_order:
            return  # already re-opening with it
        f = pb.SensorFrame.FromString(first.payload)
        f.in_order = False
        payload = f.SerializeToString()
        self._pending_bytes += len(payload) - len(first.payload)
        self._pending[0] = _Pending(first.seq, payload, False)
        self.stats["reopens"] += 1
        self._resent_since_progress = False

    def _check_progress(self):
        if not self._pending:
            self._gap = False
            return
        now = time.monotonic()
        if self._shared_since is not None and now - self._shared_since > self._shared_timeout:
            raise StreamConflict(f"gateway_id {self.gateway_id!r} array {self.array_id} is in use by another live "
                                 f"gateway: the daemon has refused this one's frames (reason shared) for "
                                 f"{self._shared_timeout:g} s; give every gateway its own id "
                                 f"({len(self._pending)} frames not applied)")
        if now - self._progress > self._ack_timeout:
            raise TimeoutError(f"the daemon has acknowledged nothing for {self._ack_timeout:g} s "
                               f"({len(self._pending)} frames waiting, last acknowledged frame_seq {self._acked})")
        # A gap: resend at once, but once per ack progress (gaps reported after
        # our own resend are the older frames still draining ahead of it).
        stalled = now - self._progress > self._resend_after and now - self._last_resend > self._resend_after
        gap = self._gap and not self._resent_since_progress
        self._gap = False
        if not stalled and not gap:
            return
        self._last_resend = now
        self._resent_since_progress = True
        self.stats["resend_rounds"] += 1
        self.stats["resent"] += self._next_send
        self._next_send = 0
        self._send_due()
