"""Control: change the isovalue or the normal estimator of a running daemon.

The daemon answers with a new epoch: every subscriber resyncs to the surface
under the new settings. Only an operator's key may send one when CURVE is on.

    ctl = isostream.Control(snapshot="tcp://127.0.0.1:5556")
    epoch = ctl.send(isovalue=0.1, estimator="lsn")
    ctl.close()
"""
import math

from . import isostream_pb2 as pb
from . import wire

ESTIMATORS = {"central": pb.ESTIMATOR_CENTRAL, "lsn": pb.ESTIMATOR_LSN, "spline": pb.ESTIMATOR_SPLINE,
              "edge-trilinear": pb.ESTIMATOR_EDGE_TRILINEAR, "auto": pb.ESTIMATOR_AUTO}


class Control(wire.Peer):
    """Raises ValueError (the argument named) for bad arguments,
    ProtocolError when the daemon refuses, TimeoutError when it does not answer."""

    def __init__(self, snapshot="tcp://127.0.0.1:5556", curve_server=None, curve_key=None, *, isovalue=None,
                 estimator=None, timeout=5.0):
        """With ``isovalue`` and/or ``estimator`` the Control is sent at once
        (its new epoch in ``.epoch``); otherwise call ``send``."""
        self._snapshot = wire.check_endpoint("snapshot", snapshot)
        self._curve = wire.curve_options(curve_server, curve_key)
        super().__init__()
        self.epoch = None
        if isovalue is not None or estimator is not None:
            try:
                self.send(isovalue=isovalue, estimator=estimator, timeout=timeout)
            except BaseException:
                self.close()
                raise

    def send(self, isovalue=None, estimator=None, timeout=5.0, *, iso=None, normals=None):
        """Sets ``isovalue`` (a finite number) and/or ``estimator`` (central,
        lsn, spline, edge-trilinear or auto; ``iso`` and ``normals`` are the
        same, by the command line's names); returns the daemon's new epoch."""
        if iso is not None:
            if isovalue is not None:
                raise ValueError("iso, isovalue: give one of them")
            isovalue = iso
        if normals is not None:
            if estimator is not None:
                raise ValueError("normals, estimator: give one of them")
            estimator = normals
        if isovalue is None and estimator is None:
            raise ValueError("isovalue, estimator: give at least one")
        c = pb.Control()
        if isovalue is not None:
            if isinstance(isovalue, bool) or not isinstance(isovalue, (int, float)) or not math.isfinite(isovalue):
                raise ValueError(f"isovalue: {isovalue!r} is not a finite number")
            c.isovalue = float(isovalue)
        if estimator is not None:
            if estimator not in ESTIMATORS:
                raise ValueError(f"estimator: {estimator!r} is not one of {', '.join(ESTIMATORS)}")
            c.estimator = ESTIMATORS[estimator]
        if not isinstance(timeout, (int, float)) or not timeout > 0:
            raise ValueError(f"timeout: {timeout!r} is not a positive number of seconds")
        reply = []

        def on_reply(h, _topic, payload):
            if h.kind != pb.KIND_CONTROL_REPLY:
                return False
            reply.append(pb.ControlReply.FromString(payload))
            return True

        # Not resent on a fresh DEALER: a Control applied twice would start two epochs.
        wire.request(self._ctx, self._snapshot, self._curve, wire.CONTROL_TOPIC, pb.KIND_CONTROL,
                     c.SerializeToString(), timeout, on_reply, retry_every=timeout)
        if not reply[0].ok:
            raise wire.ProtocolError(f"the daemon refused the Control: {reply[0].error}")
        self.epoch = reply[0].epoch
        return self.epoch

    __call__ = send
