"""The wire of docs/PROTOCOL.md: three-part messages, topics, requests.

Every message is ``[topic][Header][payload]``; ``Header.schema`` is 1. This
module holds what the gateway, the subscriber and the control client share:
the header, the topics, CURVE on a socket, and the request/reply exchange on
a DEALER (a request is sent again on a fresh DEALER every ``retry_every``
seconds until answered, as a daemon that died and came back has forgotten
it; a ``RequestError`` with ``retry_after_ms > 0`` means "busy, ask again").
"""
import time

import zmq

from . import isostream_pb2 as pb
from .keys import read_certificate

SCHEMA = 1
SHARD = b"00"
BRICK_PREFIX = b"M/" + SHARD + b"/"
HEARTBEAT_TOPIC = b"H/" + SHARD
INFO_TOPIC = b"I/" + SHARD
SNAPSHOT_REQUEST_TOPIC = b"ICANHAZ"
SNAPSHOT_END_TOPIC = b"KTHXBAI"
CONTROL_TOPIC = b"CONTROL"
STREAM_QUERY_TOPIC = b"STREAM"

MAX_ID_BYTES = 64


class Peer:
    """What Gateway, Subscriber and Control share: a ZeroMQ context of their
    own, whose sockets close() (or the end of a ``with`` block) closes."""

    def __init__(self):
        self._ctx = zmq.Context()

    def close(self):
        """Closes every socket of this object (linger 0: what is unsent is dropped)."""
        if self._ctx is not None:
            self._ctx.destroy(linger=0)
            self._ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ProtocolError(RuntimeError):
    """The daemon refused a request (its ``RequestError`` or ``ControlReply`` text is the message)."""


def header(kind, epoch=0, seq=0):
    """An encoded ``Header`` of ``kind`` stamped with the wall clock."""
    return pb.Header(schema=SCHEMA, kind=kind, epoch=epoch, seq=seq, sent_unix_ns=time.time_ns()).SerializeToString()


def parse(parts):
    """``(topic, Header, payload)`` of a received message, or None for one this
    module cannot read (wrong part count, a header that does not decode or
    another schema): a peer skips those."""
    if len(parts) != 3:
        return None
    try:
        h = pb.Header.FromString(parts[1])
    except Exception:  # protobuf's DecodeError, and anything a damaged header raises
        return None
    if h.schema != SCHEMA:
        return None
    return parts[0], h, parts[2]


def check_identity(name, value):
    """A gateway id as the daemon wants it: 1-64 bytes of printable ASCII without spaces."""
    if not isinstance(value, str):
        raise ValueError(f"{name}: a str, not {type(value).__name__}")
    raw = value.encode("utf-8")
    if not 1 <= len(raw) <= MAX_ID_BYTES or any(c <= 0x20 or c >= 0x7F for c in raw):
        raise ValueError(f"{name}: {value!r} is not 1-{MAX_ID_BYTES} printable ASCII characters without spaces")
    return value


def check_endpoint(name, value):
    if not isinstance(value, str) or "://" not in value:
        raise ValueError(f"{name}: {value!r} is not a ZeroMQ endpoint (tcp://host:port, ipc://path)")
    return value


def curve_options(curve_server, curve_key):
    """The CURVE client settings from the daemon's public certificate and our
    secret one (paths, as ``--curve-server`` and ``--curve-key``), or None
    when both are None. Raises ValueError naming the argument that is wrong."""
    if curve_server is None and curve_key is None:
        return None
    if curve_server is None or curve_key is None:
        raise ValueError("curve_server and curve_key: CURVE needs both (the daemon's public certificate and yours)")
    try:
        server = read_certificate(curve_server)
    except (OSError, ValueError) as e:
        raise ValueError(f"curve_server: {e}") from None
    try:
        mine = read_certificate(curve_key)
    except (OSError, ValueError) as e:
        raise ValueError(f"curve_key: {e}") from None
    if mine.secret_key is None:
        raise ValueError(f"curve_key: {curve_key} is a public certificate; give the secret one (NAME.key_secret)")
    if not zmq.has("curve"):
        raise ValueError("curve_server: this libzmq has no CURVE support")
    return (server.public_key, mine.public_key, mine.secret_key)


def socket(ctx, kind, curve):
    """A socket of ``kind`` with linger 0 and, when ``curve`` is set, CURVE on."""
    s = ctx.socket(kind)
    s.linger = 0
    if curve is not None:
        s.curve_serverkey = curve[0].encode()
        s.curve_publickey = curve[1].encode()
        s.curve_secretkey = curve[2].encode()
    return s


def request(ctx, endpoint, curve, topic, kind, payload, timeout, on_reply, retry_every=1.0):
    """Sends ``[topic][Header{kind}][payload]`` on a DEALER and passes every
    reply part triple to ``on_reply(header, topic, payload)`` until it returns
    True. Raises TimeoutError after ``timeout`` seconds without the whole
    answer and ProtocolError when the daemon refuses the request."""
    deadline = time.monotonic() + timeout
    message = [topic, header(kind), payload]
    while True:
        dealer = socket(ctx, zmq.DEALER, curve)
        try:
            dealer.connect(endpoint)
            dealer.send_multipart(message)
            resend_at = time.monotonic() + retry_every
            while True:
                now = time.monotonic()
                if now >= deadline:
                    raise TimeoutError(f"no answer from {endpoint} within {timeout:g} s")
                if now >= resend_at:
                    break  # a fresh DEALER: the daemon we asked may have died
                if not dealer.poll(int(1000 * min(deadline - now, resend_at - now, 0.2)) + 1):
                    continue
                got = parse(dealer.recv_multipart())
                if got is None:
                    continue
                t, h, p = got
                if h.kind == pb.KIND_REQUEST_ERROR:
                    err = pb.RequestError.FromString(p)
                    if err.retry_after_ms == 0:
                        raise ProtocolError(f"{endpoint} refused the request: {err.error}")
                    time.sleep(min(err.retry_after_ms / 1000.0, max(0.0, deadline - time.monotonic())))
                    break
                resend_at = time.monotonic() + max(retry_every, 5.0)  # answering: a long snapshot is not a dead daemon
                if on_reply(h, t, p):
                    return
        finally:
            dealer.close()
