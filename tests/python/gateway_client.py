#!/usr/bin/python3
"""An independent gateway, written from docs/PROTOCOL.md alone (pyzmq and the
schema compiled by protoc), against the real isostreamd.

The daemon starts with an empty grid of uneven dims and spacing (every
sample missing). The gateway fills it with an analytic field and 6 %
dropouts, in boxes that do not line up with the bricks, using every sample
encoding the document defines:

  * dense with valid_bits (LSB first; a dropout's value is junk, ignored),
  * dense without valid_bits, dropouts as NaN and +inf,
  * sparse (index_delta from the box-local index; unlisted = dropout),

then sends a second pass over some boxes with other values (a later frame
replaces samples: a dropout can come back and a sample can drop out). It
follows "Acknowledgements": StreamQuery first (a new stream stands at 0),
frames in_order with consecutive frame_seq, an old frame resent and refused
(stale), not applied twice, and an Ack whose durable_frame_seq and
frames_applied cover every frame.

Two Clone subscribers (wire_peers.py), one from the start and one that
joins after the last Ack, must then hold exactly the offline `isostream
extract` of the grid the gateway sent (written here as NRRD), with flag
bit 0 exactly on the vertices next to a dropout, and GridInfo must give the
daemon's dims, spacing and origin.

Then, as an operator: a Control with a NaN isovalue is refused (ok false,
same epoch), an unreadable request is answered RequestError, and a Control
to isovalue 0.25 with central differences starts a later epoch; a third
subscriber, following since before it, resyncs and must hold the offline
extract at the new isovalue and estimator.

Usage: gateway_client.py ISOSTREAMD ISOSTREAM PROTO_FILE WORKDIR
Exit 77 (skipped) when pyzmq or python protobuf is missing.
"""
import math
import os
import random
import struct
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import wire_peers as wp  # noqa: E402  (exits 77 without pyzmq or python protobuf)
from wire_peers import Failure, check, zmq  # noqa: E402

DIMS = (21, 18, 25)
SPACING = (0.5, 1.0, 0.75)
ORIGIN = (-5.0, -8.5, -9.0)
BOX = (7, 5, 6)  # points per frame box: not a multiple of the bricks' 6 cells
GATEWAY = "pygw"


def field(i, j, k, phase):
    x, y, z = (ORIGIN[a] + c * SPACING[a] for a, c in enumerate((i, j, k)))
    return (x / 3.5) ** 2 + (y / 6) ** 2 + (z / 7) ** 2 - 1 + 0.15 * math.sin(1.3 * x + phase) * math.cos(0.7 * y)


def boxes():
    for z0 in range(0, DIMS[2], BOX[2]):
        for y0 in range(0, DIMS[1], BOX[1]):
            for x0 in range(0, DIMS[0], BOX[0]):
                yield (x0, y0, z0), tuple(min(BOX[a], DIMS[a] - o) for a, o in enumerate((x0, y0, z0)))


def frame(seq, origin, size, grid, rng, phase, encoding):
    """A SensorFrame of the box, x fastest, with ~6 % dropouts; writes what it sends into `grid`
    (NaN = dropout)."""
    pb = wp.pb
    values, valid = [], []
    for k in range(size[2]):
        for j in range(size[1]):
            for i in range(size[0]):
                p = (origin[0] + i, origin[1] + j, origin[2] + k)
                ok = rng.random() >= 0.06
                v = field(*p, phase)
                values.append(v)
                valid.append(ok)
                grid[p[0] + DIMS[0] * (p[1] + DIMS[1] * p[2])] = struct.unpack("<f", struct.pack("<f", v))[0] if ok \
                    else math.nan
    f = pb.SensorFrame(gateway_id=GATEWAY, array_id=0, frame_seq=seq, capture_unix_ns=time.time_ns(),
                       in_order=True)
    f.box.x0, f.box.y0, f.box.z0 = origin
    f.box.nx, f.box.ny, f.box.nz = size
    if encoding == "dense-bits":
        bits = bytearray((len(values) + 7) // 8)
        for n, ok in enumerate(valid):
            if ok:
                bits[n // 8] |= 1 << (n % 8)
        f.dense.values_f32le = struct.pack(f"<{len(values)}f", *(v if ok else 12345.0 for v, ok in zip(values, valid)))
        f.dense.valid_bits = bytes(bits)
    elif encoding == "dense-nan":
        junk = [math.nan, math.inf]
        f.dense.values_f32le = struct.pack(
            f"<{len(values)}f", *(v if ok else junk[n % 2] for n, (v, ok) in enumerate(zip(values, valid))))
    else:
        last = None
        for n, (v, ok) in enumerate(zip(values, valid)):
            if ok:
                f.sparse.index_delta.append(n if last is None else n - last)
                f.sparse.value.append(v)
                last = n
    return f


def send(push, f):
    header = wp.pb.Header(schema=1, kind=wp.pb.KIND_FRAME, sent_unix_ns=time.time_ns()).SerializeToString()
    push.send_multipart([f"F/{GATEWAY}".encode(), header, f.SerializeToString()])


def stream_query(ctx, endpoint):
    dealer = ctx.socket(zmq.DEALER)
    dealer.linger = 0
    dealer.connect(endpoint)
    dealer.send_multipart([b"STREAM", wp.pb.Header(schema=1, kind=wp.pb.KIND_STREAM_QUERY).SerializeToString(),
                           wp.pb.StreamQuery(gateway_id=GATEWAY, array_id=0).SerializeToString()])
    try:
        check(dealer.poll(20000), "no answer to StreamQuery in 20 s")
        topic, header, payload = wp.parse(dealer.recv_multipart())
        check(header.kind == wp.pb.KIND_ACK and topic == b"A/", f"StreamQuery answered kind {header.kind} {topic!r}")
        return wp.pb.Ack.FromString(payload)
    finally:
        dealer.close()


def wait_ack(sub, want_seq, timeout_s):
    """Acks on our topic until one covers want_seq; returns it."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if not sub.poll(100):
            continue
        topic, header, payload = wp.parse(sub.recv_multipart())
        check(header.kind == wp.pb.KIND_ACK, f"kind {header.kind} under our ack topic")
        ack = wp.pb.Ack.FromString(payload)
        if ack.gateway_id != GATEWAY:
            continue  # a longer id under the same prefix
        check(not ack.gap, f"an Ack with gap at {ack.durable_frame_seq}")
        if ack.durable_frame_seq >= want_seq:
            return ack
    raise Failure(f"no Ack for frame {want_seq} within {timeout_s} s")


def request(ctx, endpoint, parts):
    """One request on a fresh DEALER; the parsed reply."""
    dealer = ctx.socket(zmq.DEALER)
    dealer.linger = 0
    dealer.connect(endpoint)
    dealer.send_multipart(parts)
    try:
        check(dealer.poll(20000), f"no reply to {parts[0]!r} in 20 s")
        return wp.parse(dealer.recv_multipart())
    finally:
        dealer.close()


def control(ctx, endpoint, **fields):
    topic, header, payload = request(ctx, endpoint, [
        b"CONTROL", wp.pb.Header(schema=1, kind=wp.pb.KIND_CONTROL).SerializeToString(),
        wp.pb.Control(**fields).SerializeToString()])
    check(topic == b"CONTROL" and header.kind == wp.pb.KIND_CONTROL_REPLY, f"Control answered {topic!r}")
    return wp.pb.ControlReply.FromString(payload)


def write_nrrd(path, grid):
    with open(path, "wb") as out:
        out.write((f"NRRD0004\ntype: float\ndimension: 3\nspace dimension: 3\nsizes: {DIMS[0]} {DIMS[1]} {DIMS[2]}\n"
                   f"space directions: ({SPACING[0]!r},0,0) (0,{SPACING[1]!r},0) (0,0,{SPACING[2]!r})\n"
                   f"space origin: ({ORIGIN[0]!r},{ORIGIN[1]!r},{ORIGIN[2]!r})\nendian: little\nencoding: raw\n\n")
                  .encode())
        out.write(struct.pack(f"<{len(grid)}f", *grid))


def main():
    with wp.Run(sys.argv) as run:
        # Spatial estimation only: sample histories are not in the grid sent,
        # so an offline extraction of it reproduces the daemon without them.
        run.start_daemon(["--dims", *map(str, DIMS), "--spacing", *map(repr, SPACING), "--origin",
                          *map(repr, ORIGIN), "--iso", "0", "--brick", "6", "--tick-ms", "5", "--history-frames", "0"])
        acks = run.ctx.socket(zmq.SUB)
        acks.linger = 0
        acks.setsockopt(zmq.SUBSCRIBE, f"A/{GATEWAY}".encode())
        acks.connect(run.ipc("p"))
        where = stream_query(run.ctx, run.ipc("s"))  # also waits for the daemon to be up
        check(where.durable_frame_seq == 0, f"a new stream stands at {where.durable_frame_seq}")
        run.subscriber("early")
        push = run.ctx.socket(zmq.PUSH)
        push.linger = 2000
        push.connect(run.ipc("f"))

        grid = [math.nan] * (DIMS[0] * DIMS[1] * DIMS[2])
        rng = random.Random(7)
        encodings = ["dense-bits", "dense-nan", "sparse"]
        frames = [frame(n + 1, o, s, grid, rng, 0.0, encodings[n % 3]) for n, (o, s) in enumerate(boxes())]
        first_pass = len(frames)
        for n, (o, s) in enumerate(list(boxes())[::4]):  # a second pass: new values, new dropouts
            frames.append(frame(len(frames) + 1, o, s, grid, rng, 0.8, encodings[(n + 1) % 3]))
        for f in frames:
            send(push, f)
            time.sleep(0.002)
        ack = wait_ack(acks, len(frames), 60)
        send(push, frames[1])  # an old frame again: refused (stale), acknowledged again, not applied twice
        time.sleep(0.3)
        again = stream_query(run.ctx, run.ipc("s"))
        check(ack.frames_applied == len(frames) and again.frames_applied == len(frames),
              f"frames_applied {ack.frames_applied} / {again.frames_applied} for {len(frames)} frames")
        check(again.durable_frame_seq == len(frames) and not ack.durable,
              f"stream at {again.durable_frame_seq}, durable {ack.durable} (no --state-dir)")
        print(f"gateway: {len(frames)} frames ({first_pass} + {len(frames) - first_pass} repeats of boxes) "
              f"acknowledged, an old one resent and not applied twice")

        run.subscriber("late")
        run.finish_subscribers()
        info = run.subs[-1].info
        check(tuple(info.dims) == DIMS and tuple(info.spacing) == SPACING and tuple(info.origin) == ORIGIN,
              f"GridInfo {list(info.dims)} {list(info.spacing)} {list(info.origin)}")

        sent = run.path("sent.nrrd")
        write_nrrd(sent, grid)
        offline = run.offline_extract(sent, 0)
        dropouts = sum(1 for v in grid if math.isnan(v))
        for s in run.subs:
            nv, nt, flagged = wp.compare_with_offline(s, offline, grid)
            check(flagged > 0, f"{s.name}: no vertex flagged with {dropouts} dropouts")
            print(f"{s.name}: {s.snapshots} snapshot(s), {s.deltas} deltas; {len(s.bricks)} bricks merged to {nv} "
                  f"vertices ({flagged} flagged), {nt} triangles = the offline extract of the grid sent")

        # "Control" and "Malformed requests": a refused Control and an unreadable
        # request change nothing and are answered; a new isovalue and estimator
        # start a later epoch, which a subscriber already following resyncs to.
        epoch = run.subs[-1].epoch
        watcher = run.subscriber("through-control")
        deadline = time.time() + 30
        while watcher.epoch is None and not run.errors:  # its snapshot of the current epoch
            check(time.time() < deadline, "no snapshot for the watcher in 30 s")
            time.sleep(0.05)
        refused = control(run.ctx, run.ipc("s"), isovalue=math.nan)
        check(not refused.ok and refused.error and refused.epoch == epoch, f"a NaN isovalue: {refused}")
        topic, header, payload = request(run.ctx, run.ipc("s"), [b"CONTROL", b"\xff\xff\xff", b"x"])
        check(topic == b"ERROR" and header.kind == wp.pb.KIND_REQUEST_ERROR and wp.pb.RequestError.FromString(
            payload).error, f"an unreadable header answered {topic!r} kind {header.kind}")
        changed = control(run.ctx, run.ipc("s"), isovalue=0.25, estimator=wp.pb.ESTIMATOR_CENTRAL)
        check(changed.ok and changed.epoch > epoch, f"Control to iso 0.25: {changed} (epoch was {epoch})")
        run.finish_subscribers()
        check(watcher.epoch == changed.epoch and watcher.resyncs >= 1,
              f"the watcher is at epoch {watcher.epoch} after {watcher.resyncs} resyncs, want {changed.epoch}")
        check(abs(watcher.info.isovalue - 0.25) < 1e-7 and watcher.info.estimator == wp.pb.ESTIMATOR_CENTRAL,
              f"GridInfo after Control: iso {watcher.info.isovalue}, estimator {watcher.info.estimator}")
        offline = run.offline_extract(sent, 0.25, "--normals", "central")
        nv, nt, flagged = wp.compare_with_offline(watcher, offline, grid)
        print(f"{watcher.name}: a refused Control and a malformed request answered; after Control "
              f"(iso 0.25, central) {watcher.resyncs} resync(s) to the new epoch, {nv} vertices ({flagged} flagged), "
              f"{nt} triangles = the offline extract at the new isovalue")


if __name__ == "__main__":
    main()
