"""What an independent peer of isostreamd needs, written from docs/PROTOCOL.md
alone: pyzmq, the schema compiled by protoc, PLY and NRRD readers. Used by
clone_client.py (subscribers) and gateway_client.py (a gateway); not a
library of ours, so the tests check the document, not our C++ client code.
"""
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time

try:
    import zmq
    import google.protobuf  # noqa: F401
except ImportError as e:
    print(f"skipped: {e} (install python3-zmq python3-protobuf)")
    sys.exit(77)  # ctest's SKIP_RETURN_CODE

pb = None  # the protoc-generated module (load_schema)


class Failure(Exception):
    pass


def check(cond, msg):
    if not cond:
        raise Failure(msg)


def morton_topic(bx, by, bz):
    digits = []
    for level in range(20, -1, -1):
        digits.append(str(((bx >> level) & 1) | (((by >> level) & 1) << 1) | (((bz >> level) & 1) << 2)))
    return "M/00/" + "".join(digits)


def parse(parts):
    check(len(parts) == 3, f"a message of {len(parts)} parts")
    header = pb.Header.FromString(parts[1])
    check(header.schema == 1, f"header schema {header.schema}")
    return parts[0], header, parts[2]


def decode_brick(topic, payload, info):
    """A BrickMesh checked against PROTOCOL.md's rules, as plain lists."""
    b = pb.BrickMesh.FromString(payload)
    check(topic.decode() == morton_topic(b.bx, b.by, b.bz),
          f"brick ({b.bx},{b.by},{b.bz}) under topic {topic!r}")
    if b.removed:
        return b, None
    check(len(b.positions_f32le) % 12 == 0, "positions are not whole float triples")
    nv = len(b.positions_f32le) // 12
    check(len(b.normals_f32le) == 12 * nv, "normals and positions differ in count")
    check(len(b.keys_u64le) == 8 * nv, "keys and positions differ in count")
    check(len(b.indices_u32le) % 12 == 0, "indices are not whole triangles")
    check(len(b.vertex_flags) in (0, nv), f"{len(b.vertex_flags)} flag bytes for {nv} vertices")
    pos = struct.unpack(f"<{3 * nv}f", b.positions_f32le)
    nor = struct.unpack(f"<{3 * nv}f", b.normals_f32le)
    keys = struct.unpack(f"<{nv}Q", b.keys_u64le)
    idx = struct.unpack(f"<{len(b.indices_u32le) // 4}I", b.indices_u32le)
    flags = bytes(b.vertex_flags) if b.vertex_flags else bytes(nv)
    check(nv > 0 and idx, "a brick that is not removed has no triangles")
    check(max(idx) < nv, "a triangle index past the brick's vertices")
    check(all(f & ~1 == 0 for f in flags), "a reserved flag bit is set")
    nx, ny, nz = info.dims
    for v in range(nv):
        p, n = pos[3 * v:3 * v + 3], nor[3 * v:3 * v + 3]
        check(all(math.isfinite(c) for c in p + n), f"a non-finite vertex {p} {n}")
        length = math.sqrt(sum(c * c for c in n))
        check(length == 0 or abs(length - 1) < 1e-5, f"normal {n} is neither unit nor zero")
        p0, axis = divmod(keys[v], 3)
        x, rest = p0 % nx, p0 // nx
        grid_point = (x, rest % ny, rest // ny)
        check(grid_point[2] < nz and grid_point[axis] + 1 < info.dims[axis], f"key {keys[v]} is off the grid")
        for a in range(3):
            lo = info.origin[a] + grid_point[a] * info.spacing[a]
            hi = lo + (info.spacing[a] if a == axis else 0)
            slack = 1e-5 * max(1.0, abs(lo), abs(hi))
            check(lo - slack <= p[a] <= hi + slack, f"vertex {p} is not on the edge of key {keys[v]}")
    return b, {"pos": pos, "nor": nor, "keys": keys, "idx": idx, "flags": flags}


class Subscriber:
    """The Clone pattern of PROTOCOL.md, "Subscribers"."""

    def __init__(self, ctx, pub, snap, name):
        self.ctx, self.snap, self.name = ctx, snap, name
        self.sub = ctx.socket(zmq.SUB)
        self.sub.linger = 0
        self.sub.rcvhwm = 100000
        for prefix in (b"M/00/", b"H/00", b"I/00"):
            self.sub.setsockopt(zmq.SUBSCRIBE, prefix)
        self.sub.connect(pub)
        self.info, self.epoch, self.last = None, None, 0
        self.bricks = {}
        self.snapshots = self.deltas = self.resyncs = 0
        self.quiet_heartbeats = 0  # consecutive heartbeats at our seq with no delta between

    def snapshot(self):
        dealer = self.ctx.socket(zmq.DEALER)
        dealer.linger = 0
        dealer.connect(self.snap)
        request = [b"ICANHAZ", pb.Header(schema=1, kind=pb.KIND_SNAPSHOT_REQUEST).SerializeToString(),
                   pb.SnapshotRequest().SerializeToString()]
        dealer.send_multipart(request)
        info, bricks, deadline = None, {}, time.time() + 30
        try:
            while True:
                check(time.time() < deadline, f"{self.name}: no whole snapshot within 30 s")
                if not dealer.poll(200):
                    continue
                topic, header, payload = parse(dealer.recv_multipart())
                if header.kind == pb.KIND_REQUEST_ERROR:
                    err = pb.RequestError.FromString(payload)
                    check(err.retry_after_ms > 0, f"snapshot refused: {err.error}")
                    time.sleep(err.retry_after_ms / 1000)
                    dealer.send_multipart(request)
                    info, bricks = None, {}
                elif header.kind == pb.KIND_GRID_INFO:
                    check(topic == b"I/00" and info is None and not bricks, "GridInfo is not the snapshot's first")
                    info = pb.GridInfo.FromString(payload)
                elif header.kind == pb.KIND_BRICK:
                    check(info is not None, "a snapshot brick before GridInfo")
                    check(header.seq == 0, f"a snapshot brick with seq {header.seq}")
                    check(header.epoch == info.epoch, "a snapshot brick of another epoch")
                    b, mesh = decode_brick(topic, payload, info)
                    check(mesh is not None, "a removed brick in a snapshot")
                    bricks[(b.bx, b.by, b.bz)] = mesh
                elif header.kind == pb.KIND_SNAPSHOT_END:
                    check(topic == b"KTHXBAI", f"SnapshotEnd under topic {topic!r}")
                    end = pb.SnapshotEnd.FromString(payload)
                    check(info is not None, "SnapshotEnd without GridInfo")
                    check(end.bricks == len(bricks), f"SnapshotEnd counts {end.bricks} bricks, {len(bricks)} came")
                    check(end.epoch == info.epoch == header.epoch, "the snapshot's epochs disagree")
                    self.info, self.epoch, self.last, self.bricks = info, end.epoch, end.seq, bricks
                    self.snapshots += 1
                    self.quiet_heartbeats = 0
                    return
                else:
                    raise Failure(f"kind {header.kind} in a snapshot")
        finally:
            dealer.close()

    def until_quiet(self, deadline):
        """Deltas until two heartbeats in a row, counted from now, find us at the daemon's seq:
        everything applied before this call has been published and is held."""
        self.quiet_heartbeats = 0
        while self.quiet_heartbeats < 2:
            check(time.time() < deadline, f"{self.name}: not quiet before the deadline")
            self.poll(100)

    def resync(self):
        self.resyncs += 1
        self.snapshot()

    def poll(self, timeout_ms):
        """Handle what the SUB holds; False when nothing came in timeout_ms."""
        if not self.sub.poll(timeout_ms):
            return False
        while True:
            try:
                parts = self.sub.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return True
            topic, header, payload = parse(parts)
            if header.epoch < self.epoch:
                continue  # an epoch we already left
            if header.epoch > self.epoch:
                self.resync()
                continue
            if header.kind == pb.KIND_BRICK:
                if header.seq <= self.last:
                    continue
                if header.seq > self.last + 1:
                    self.resync()
                    continue
                b, mesh = decode_brick(topic, payload, self.info)
                key = (b.bx, b.by, b.bz)
                if mesh is None:
                    self.bricks.pop(key, None)
                else:
                    self.bricks[key] = mesh
                self.last = header.seq
                self.deltas += 1
                self.quiet_heartbeats = 0
            elif header.kind == pb.KIND_HEARTBEAT:
                beat = pb.Heartbeat.FromString(payload)
                if beat.seq > self.last:
                    self.resync()
                elif beat.seq == self.last:
                    self.quiet_heartbeats += 1
            elif header.kind == pb.KIND_GRID_INFO:
                pass  # our epoch's GridInfo again: nothing new
            else:
                raise Failure(f"kind {header.kind} on the PUB socket")


def follow(sub, done, errors):
    """Snapshot, then deltas until `done` is set and the subscriber is quiet (Subscriber.until_quiet)."""
    try:
        sub.snapshot()
        deadline = time.time() + 120
        while not done.is_set():
            check(time.time() < deadline, f"{sub.name}: the stream did not end in 120 s")
            sub.poll(100)
        sub.until_quiet(deadline)
    except Exception as e:  # noqa: BLE001 - reported by the main thread
        errors.append(f"{sub.name}: {e!r}")


def merged(sub):
    """The bricks merged by key: vertex key -> (position, normal, flag), triangles as key triples."""
    vertices, triangles = {}, []
    for mesh in sub.bricks.values():
        for v, key in enumerate(mesh["keys"]):
            record = (mesh["pos"][3 * v:3 * v + 3], mesh["nor"][3 * v:3 * v + 3], mesh["flags"][v])
            seen = vertices.setdefault(key, record)
            check(seen == record, f"key {key} differs between two bricks: {seen} vs {record}")
        idx = mesh["idx"]
        for t in range(0, len(idx), 3):
            triangles.append(tuple(mesh["keys"][i] for i in idx[t:t + 3]))
    return vertices, triangles


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().split("\n")
    check("format binary_little_endian 1.0" in header, "not a little-endian PLY")
    nv = int(next(h for h in header if h.startswith("element vertex")).split()[2])
    nf = int(next(h for h in header if h.startswith("element face")).split()[2])
    verts = struct.unpack_from(f"<{6 * nv}f", data, end)
    off = end + 24 * nv
    faces = []
    for _ in range(nf):
        check(data[off] == 3, "a PLY face that is not a triangle")
        faces.append(struct.unpack_from("<3i", data, off + 1))
        off += 13
    return [tuple(verts[6 * v:6 * v + 3]) for v in range(nv)], [tuple(verts[6 * v + 3:6 * v + 6]) for v in range(nv)], faces


def read_nrrd_floats(path):
    data = open(path, "rb").read()
    end = data.index(b"\n\n") + 2
    header = data[:end].decode()
    check("type: float" in header and "encoding: raw" in header and "endian: little" in header,
          "the saved grid is not raw little-endian float NRRD")
    return struct.unpack(f"<{(len(data) - end) // 4}f", data[end:])


def angle(a, b):
    dot = sum(x * y for x, y in zip(a, b))
    na, nb = math.sqrt(sum(x * x for x in a)), math.sqrt(sum(x * x for x in b))
    return math.acos(max(-1.0, min(1.0, dot / (na * nb))))


def compare_with_offline(sub, offline_ply, grid_values):
    """The subscriber's bricks merged by key against an offline extract of the same grid
    (triangles, normals) and the grid itself (flag bit 0 = an endpoint is a dropout).
    Returns (vertices, triangles, flagged)."""
    vertices, triangles = merged(sub)
    positions, normals, faces = read_ply(offline_ply)
    mine = sorted(tuple(vertices[k][0] for k in t) for t in triangles)
    theirs = sorted(tuple(positions[i] for i in f) for f in faces)
    check(len(mine) == len(theirs), f"{sub.name}: {len(mine)} triangles, offline extract {len(theirs)}")
    check(mine == theirs, f"{sub.name}: the triangles differ from the offline extract")
    offline_normal = dict(zip(positions, normals))
    for key, (p, n, flag) in vertices.items():
        m = offline_normal[p]
        zero_n, zero_m = not any(n), not any(m)
        check(zero_n == zero_m and (zero_n or angle(n, m) <= 1e-5),
              f"{sub.name}: normal {n} at {p}, offline {m}")
        nx, ny, _ = sub.info.dims
        p0, axis = divmod(key, 3)
        stride = (1, nx, nx * ny)[axis]
        unmeasured = math.isnan(grid_values[p0]) or math.isnan(grid_values[p0 + stride])
        check(bool(flag) == unmeasured, f"{sub.name}: key {key} flag {flag}, endpoint unmeasured {unmeasured}")
    flagged = sum(1 for _, _, f in vertices.values() if f)
    return len(vertices), len(triangles), flagged




def load_schema(proto_file):
    """Compile the .proto with protoc into a temporary folder and import it; returns the folder."""
    global pb
    gen = tempfile.mkdtemp(prefix="isostream_pb_")
    subprocess.run(["protoc", f"--proto_path={os.path.dirname(proto_file)}", f"--python_out={gen}",
                    os.path.basename(proto_file)], check=True)
    sys.path.insert(0, gen)
    import isostream_pb2  # noqa: E402
    pb = isostream_pb2
    return gen


class Run:
    """One scenario's daemon, sockets and subscriber threads, torn down in every case.

    Usage: with Run(argv) as run: run.start_daemon([...flags]); run.subscriber("early"); ...
    A Failure inside prints FAIL and the daemon's log tail and exits 1; the
    work folder is removed only after success."""

    def __init__(self, argv):
        self.isostreamd, self.isostream, proto_file, self.work = argv[1:5]
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        # ipc paths are limited to 107 bytes, and a build folder can be deep: sockets get a short folder
        self.sockets = tempfile.mkdtemp(prefix="isowire")
        self.gen = load_schema(proto_file)
        self.ctx = zmq.Context()
        self.done, self.errors, self.threads, self.subs = threading.Event(), [], [], []
        self.daemon = None

    def ipc(self, name):
        return f"ipc://{self.sockets}/{name}"

    def path(self, name):
        return os.path.join(self.work, name)

    def start_daemon(self, flags):
        self.daemon = subprocess.Popen(
            [self.isostreamd, *flags, "--frames", self.ipc("f"), "--publish", self.ipc("p"), "--snapshot",
             self.ipc("s"), "--metrics", "", "--log-level", "warn"],
            stdout=open(self.path("daemon.out"), "w"), stderr=subprocess.STDOUT)

    def subscriber(self, name):
        """A Subscriber on its own thread (follow) until finish_subscribers and it is quiet."""
        s = Subscriber(self.ctx, self.ipc("p"), self.ipc("s"), name)
        t = threading.Thread(target=follow, args=(s, self.done, self.errors))
        t.start()
        self.subs.append(s)
        self.threads.append(t)
        return s

    def finish_subscribers(self):
        """Lets every subscriber started so far finish; the next ones follow a new phase."""
        self.done.set()
        for t in self.threads:
            t.join(150)
        check(not self.errors, "; ".join(self.errors))
        check(all(not t.is_alive() for t in self.threads), "a subscriber did not finish")
        self.done, self.threads = threading.Event(), []

    def offline_extract(self, grid_file, iso, *flags):
        out = self.path("offline.ply")
        x = subprocess.run([self.isostream, "extract", grid_file, "--iso", repr(iso), *flags, "-o", out],
                           capture_output=True, text=True)
        check(x.returncode == 0, f"isostream extract exit {x.returncode}: {x.stderr}")
        return out

    def __enter__(self):
        return self

    def __exit__(self, kind, error, trace):
        failed = kind is not None
        if kind is Failure:
            print("FAIL:", error)
            if os.path.exists(self.path("daemon.out")):
                print("daemon log (tail):", open(self.path("daemon.out")).read()[-2000:])
        self.done.set()
        for t in self.threads:
            t.join(5)
        self.ctx.destroy(linger=0)
        shutil.rmtree(self.gen, ignore_errors=True)
        if self.daemon is not None and self.daemon.poll() is None:
            self.daemon.terminate()
            try:
                self.daemon.wait(10)
            except subprocess.TimeoutExpired:
                self.daemon.kill()
        shutil.rmtree(self.sockets, ignore_errors=True)
        if kind is Failure:
            sys.exit(1)
        if not failed:
            shutil.rmtree(self.work, ignore_errors=True)
            print("ok")
        return False
