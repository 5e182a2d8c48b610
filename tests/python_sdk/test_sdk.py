"""The Python package (python/isostream) against a real isostreamd.

Run by ctest with the python of a venv the package was installed into with
`pip install ./python` (python.sdk_install), so what is tested is what a
user installs. argv: ISOSTREAMD ISOSTREAM WORKDIR, then unittest's own.

Each test starts its own daemon on ipc endpoints, and the surface a
Subscriber ends with is compared with an offline `isostream extract` of the
grid the Gateway sent: the same triangles (positions bit for bit), the same
normals, and flag bit 0 exactly where an edge endpoint was missing.
"""
import math
import os
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import time
import unittest

import numpy as np

import isostream

ISOSTREAMD, ISOSTREAM, WORK = sys.argv[1:4]
DIMS = (30, 26, 22)  # x, y, z
SPACING = (0.5, 0.75, 1.0)
ORIGIN = (-7.0, 1.5, 3.25)
BOX = 8


def field(phase=0.0):
    """A smooth field on the grid, (nz, ny, nx), with an isosurface at 0 crossing every brick row."""
    z, y, x = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in DIMS[::-1]), indexing="ij")
    v = np.sin(0.31 * x + phase) + np.cos(0.27 * y) + 0.8 * np.sin(0.23 * z + 0.5 * phase) - 0.2
    return v.astype(np.float32)


def boxes():
    for z0 in range(0, DIMS[2], BOX):
        for y0 in range(0, DIMS[1], BOX):
            for x0 in range(0, DIMS[0], BOX):
                yield x0, y0, z0


def write_nrrd(path, grid):
    nz, ny, nx = grid.shape
    with open(path, "wb") as f:
        f.write((f"NRRD0004\ntype: float\ndimension: 3\nspace dimension: 3\nsizes: {nx} {ny} {nz}\n"
                 f"space directions: ({SPACING[0]!r},0,0) (0,{SPACING[1]!r},0) (0,0,{SPACING[2]!r})\n"
                 f"space origin: ({ORIGIN[0]!r},{ORIGIN[1]!r},{ORIGIN[2]!r})\nendian: little\nencoding: raw\n\n")
                .encode())
        f.write(np.ascontiguousarray(grid, dtype="<f4").tobytes())


def read_ply(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().split("\n")
    nv = int(next(h for h in header if h.startswith("element vertex")).split()[2])
    nf = int(next(h for h in header if h.startswith("element face")).split()[2])
    verts = np.frombuffer(data, dtype="<f4", count=6 * nv, offset=end).reshape(nv, 6)
    faces = np.frombuffer(data, dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]), count=nf, offset=end + 24 * nv)
    assert (faces["n"] == 3).all()
    return verts[:, :3], verts[:, 3:], faces["i"]


class Daemon:
    def __init__(self, work, name, flags=()):
        self.work, self.name, self.flags = work, name, list(flags)
        # ipc paths are limited to 107 bytes: a short folder of their own
        self.ipc = tempfile.mkdtemp(prefix="isosdk")
        self.frames, self.publish, self.snapshot = (f"ipc://{self.ipc}/{name}-{s}" for s in ("f", "p", "s"))
        self.proc = None

    def start(self):
        self.log = open(os.path.join(self.work, self.name + ".log"), "a")
        self.proc = subprocess.Popen(
            [ISOSTREAMD, "--dims", *map(str, DIMS), "--spacing", *map(repr, SPACING), "--origin", *map(repr, ORIGIN),
             "--iso", "0", "--brick", "6", "--tick-ms", "5", "--frames", self.frames, "--publish", self.publish,
             "--snapshot", self.snapshot, "--metrics", "", "--log-level", "warn", *self.flags],
            stdout=self.log, stderr=subprocess.STDOUT)
        return self

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)
        self.log.close()

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        if self.proc:
            self.log.close()  # closing twice is harmless
        shutil.rmtree(self.ipc, ignore_errors=True)


class SdkTest(unittest.TestCase):
    def setUp(self):
        self.work = os.path.join(WORK, self.id().rsplit(".", 1)[-1])
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        self.daemons = []

    def tearDown(self):
        for d in self.daemons:
            d.stop()

    def daemon(self, name="d", flags=()):
        d = Daemon(self.work, name, flags).start()
        self.daemons.append(d)
        return d

    def assert_surface_is_offline_extract(self, sub, grid, *extract_flags, iso=0.0):
        """sub.mesh() against `isostream extract` of `grid` (NaN = missing)."""
        path = os.path.join(self.work, "sent.nrrd")
        write_nrrd(path, grid)
        out = os.path.join(self.work, "offline.ply")
        x = subprocess.run([ISOSTREAM, "extract", path, "--iso", repr(iso), *extract_flags, "-o", out],
                           capture_output=True, text=True)
        self.assertEqual(x.returncode, 0, x.stderr)
        positions, normals, triangles, flags = sub.mesh()
        self.assertEqual(positions.dtype, np.float32)
        self.assertEqual(triangles.shape[1], 3)
        self.assertEqual(len(flags), len(positions))
        op, on, of = read_ply(out)
        self.assertGreater(len(of), 200)
        mine = sorted(tuple(map(tuple, positions[t])) for t in triangles)
        theirs = sorted(tuple(map(tuple, op[f])) for f in of)
        self.assertEqual(len(mine), len(theirs))
        self.assertTrue(mine == theirs, "the triangles differ from the offline extract")
        normal_at = {tuple(p): n for p, n in zip(op, on)}
        flat = grid.ravel()
        nx, ny = DIMS[0], DIMS[1]
        keys = np.unique(np.concatenate([b[3] for b in sub.bricks().values()]))
        for key, p, n, f in zip(keys, positions, normals, flags):
            m = normal_at[tuple(p)]
            if not n.any() or not m.any():
                self.assertEqual(bool(n.any()), bool(m.any()), f"normal {n} at {p}, offline {m}")
            else:
                cos = float(np.dot(n, m) / (np.linalg.norm(n) * np.linalg.norm(m)))
                self.assertGreater(cos, math.cos(1e-5), f"normal {n} at {p}, offline {m}")
            p0, axis = divmod(int(key), 3)
            stride = (1, nx, nx * ny)[axis]
            self.assertEqual(bool(f & 1), bool(np.isnan(flat[p0]) or np.isnan(flat[p0 + stride])), f"flag at key {key}")
        return len(positions), len(triangles), int((flags & 1).sum())

    def send_grid(self, gw, grid, dropout=0.0, rng=None):
        """Every box of `grid`, with a fraction `dropout` of samples NaN; returns what was sent."""
        sent = grid.copy()
        for x0, y0, z0 in boxes():
            v = sent[z0:z0 + BOX, y0:y0 + BOX, x0:x0 + BOX]
            if dropout:
                v[rng.random(v.shape) < dropout] = np.nan
            gw.send((x0, y0, z0), v)
        return sent

    def test_a_gateway_and_two_subscribers_end_with_the_offline_extract(self):
        d = self.daemon()
        early = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot)
        early.sync(timeout=10.0)
        self.assertEqual(early.info()["dims"], DIMS)
        self.assertEqual(early.info()["bricks"], 0)
        gw = isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-1", array_id=0)
        sent = self.send_grid(gw, field(), 0.05, np.random.default_rng(3))
        gw.flush(timeout=30.0)
        self.assertEqual(gw.acked_seq, gw.stats["sent"])
        self.assertEqual(gw.stats["daemon_applied"], gw.stats["sent"])
        early.sync(timeout=10.0)
        late = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot)
        late.sync(timeout=10.0)
        for sub in (early, late):
            nv, nt, flagged = self.assert_surface_is_offline_extract(sub, sent)
            self.assertGreater(flagged, 0)
        info = late.info()
        self.assertEqual(info["spacing"], SPACING)
        self.assertEqual(info["origin"], ORIGIN)
        self.assertEqual(info["isovalue"], 0.0)
        self.assertEqual(info["estimator"], "auto")
        self.assertEqual(info["epoch"], early.info()["epoch"])
        self.assertEqual(info["seq"], early.info()["seq"])
        for o in (gw, early, late):
            o.close()

    def test_a_gateway_restarted_continues_its_stream(self):
        d = self.daemon()
        with isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-2") as gw:
            self.assertEqual(gw.send((0, 0, 0), field()[:4, :4, :4]), 1)
            self.assertEqual(gw.send((4, 0, 0), field()[:4, :4, 4:8]), 2)
            gw.flush(timeout=10.0)
        with isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-2") as again:
            self.assertEqual(again.send((0, 4, 0), field()[:4, 4:8, :4]), 3, "the next frame_seq after the daemon's")
            again.flush(timeout=10.0)
            self.assertEqual(again.stats["daemon_applied"], 3)

    def test_a_second_live_gateway_with_the_same_id_raises_stream_conflict(self):
        d = self.daemon()
        kwargs = dict(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-twin")
        owner = isostream.Gateway(**kwargs)
        owner.send((0, 0, 0), field()[:4, :4, :4])
        owner.flush(timeout=10.0)
        twin = isostream.Gateway(**kwargs, shared_timeout=2.0, ack_timeout=20.0)
        with self.assertRaisesRegex(isostream.StreamConflict, "another live gateway"):
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline:
                owner.send((4, 0, 0), field()[:4, :4, 4:8])  # the owner stays live
                twin.send((0, 4, 0), field()[:4, 4:8, :4])
                time.sleep(0.05)
        owner.flush(timeout=10.0)
        self.assertEqual(owner.stats["daemon_applied"], owner.stats["sent"], "the owner's frames all applied")
        self.assertGreater(twin.stats["foreign_acks"], 0)
        owner.close()
        twin.close()

    def test_frames_sent_across_a_daemon_sigkill_are_applied_once(self):
        state = os.path.join(self.work, "state")
        d = self.daemon("d", ["--state-dir", state])
        gw = isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-3",
                               resend_after=0.3)
        grid = field(0.4)
        all_boxes = list(boxes())
        half = len(all_boxes) // 2
        for x0, y0, z0 in all_boxes[:half]:
            gw.send((x0, y0, z0), grid[z0:z0 + BOX, y0:y0 + BOX, x0:x0 + BOX])
        d.kill()  # some sent, not all acknowledged
        for x0, y0, z0 in all_boxes[half:]:
            gw.send((x0, y0, z0), grid[z0:z0 + BOX, y0:y0 + BOX, x0:x0 + BOX])
        self.assertGreater(gw.unacked, 0)
        d.start()
        gw.flush(timeout=30.0)
        self.assertEqual(gw.stats["daemon_applied"], len(all_boxes), "every frame applied exactly once")
        self.assertGreater(gw.stats["resent"], 0)
        sub = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot)
        sub.sync(timeout=10.0)
        self.assert_surface_is_offline_extract(sub, grid)
        gw.close()
        sub.close()

    def test_a_daemon_restarted_without_state_is_reopened_and_resynced(self):
        d = self.daemon()
        gw = isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-4",
                               resend_after=0.3)
        sub = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot)
        self.send_grid(gw, field())
        gw.flush(timeout=30.0)
        sub.sync(timeout=10.0)
        first_epoch = sub.info()["epoch"]
        d.kill()
        d.start()  # a new epoch that knows no stream
        second = self.send_grid(gw, field(1.0))
        gw.flush(timeout=30.0)
        self.assertGreaterEqual(gw.stats["reopens"], 1)
        sub.sync(timeout=10.0)
        self.assertGreater(sub.info()["epoch"], first_epoch)
        self.assertGreaterEqual(sub.stats["resyncs"], 1)
        self.assert_surface_is_offline_extract(sub, second)
        gw.close()
        sub.close()

    def test_control_starts_an_epoch_that_a_subscriber_follows(self):
        d = self.daemon()
        gw = isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-5")
        sent = self.send_grid(gw, field(), 0.03, np.random.default_rng(5))
        gw.flush(timeout=30.0)
        sub = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot)
        sub.sync(timeout=10.0)
        before = sub.info()["epoch"]
        with isostream.Control(snapshot=d.snapshot) as ctl:
            with self.assertRaisesRegex(ValueError, "estimator"):
                ctl.send(estimator="sobel")
            with self.assertRaisesRegex(ValueError, "isovalue"):
                ctl.send(isovalue=float("nan"))
            epoch = ctl.send(isovalue=0.25, estimator="central")
        self.assertGreater(epoch, before)
        # The other spellings: sent from the constructor, and by the command line's names.
        once = isostream.Control(snapshot=d.snapshot, isovalue=0.25, estimator="central")
        self.assertGreater(once.epoch, epoch)
        first = once.epoch
        self.assertGreater(once(iso=0.25, normals="central"), first)
        epoch = once.epoch
        once.close()
        deadline = time.monotonic() + 10
        while sub.info()["epoch"] != epoch and time.monotonic() < deadline:
            sub.poll(0.1)
        sub.sync(timeout=10.0)
        self.assertEqual(sub.info()["epoch"], epoch)
        self.assertEqual(sub.info()["isovalue"], 0.25)
        self.assertEqual(sub.info()["estimator"], "central")
        self.assert_surface_is_offline_extract(sub, sent, "--normals", "central", iso=0.25)
        gw.close()
        sub.close()

    def test_bad_arguments_raise_value_error_naming_the_argument(self):
        d = self.daemon()
        cases = [
            (dict(gateway_id="has space"), "gateway_id"),
            (dict(gateway_id="x" * 65), "gateway_id"),
            (dict(array_id=-1), "array_id"),
            (dict(frames="localhost:5558"), "frames"),
            (dict(curve_server=os.path.join(self.work, "none.key")), "curve"),
            (dict(max_unacked=0), "max_unacked"),
        ]
        for kwargs, name in cases:
            args = dict(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-6")
            args.update(kwargs)
            with self.assertRaisesRegex(ValueError, name, msg=str(kwargs)):
                isostream.Gateway(**args)
        with isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-6") as gw:
            for origin, values, name in [((-1, 0, 0), np.zeros((2, 2, 2)), "origin"),
                                         ((0, 0), np.zeros((2, 2, 2)), "origin"),
                                         ((0.5, 0, 0), np.zeros((2, 2, 2)), "origin"),
                                         ((0, 0, 0), np.zeros((2, 2)), "values"),
                                         ((0, 0, 0), np.zeros((0, 2, 2)), "values"),
                                         ((0, 0, 0), np.array([[["a"]]]), "values")]:
                with self.assertRaisesRegex(ValueError, name):
                    gw.send(origin, values)
            self.assertEqual(gw.stats["sent"], 0)
        with self.assertRaisesRegex(ValueError, "snapshot"):
            isostream.Subscriber(publish=d.publish, snapshot="nowhere")
        with self.assertRaisesRegex(ValueError, "name"):
            isostream.keygen(self.work, ".hidden")
        nowhere = d.ipc + "/none"  # a short folder: ipc paths are limited to 107 bytes
        unreachable = isostream.Subscriber(publish=f"ipc://{nowhere}-p", snapshot=f"ipc://{nowhere}-s")
        with self.assertRaises(TimeoutError):
            unreachable.sync(timeout=1.0)
        unreachable.close()

    def test_keygen_and_curve_admit_only_allowed_keys(self):
        keys = os.path.join(self.work, "keys")
        for folder, name in (("server", "daemon"), ("gateways", "py-7"), ("subscribers", "viewer"),
                             ("others", "stranger")):
            public, secret = isostream.keygen(os.path.join(keys, folder), name)
            self.assertEqual(stat.S_IMODE(os.stat(secret).st_mode), 0o600)
            cert = isostream.read_certificate(secret)
            self.assertEqual(cert.public_key, isostream.read_certificate(public).public_key)
            self.assertIsNone(isostream.read_certificate(public).secret_key)
        with self.assertRaises(FileExistsError):
            isostream.keygen(os.path.join(keys, "gateways"), "py-7")
        # The C++ program reads what the package wrote, and the package what it writes.
        x = subprocess.run([ISOSTREAM, "keygen", os.path.join(keys, "cpp"), "made-by-cpp"], capture_output=True)
        self.assertEqual(x.returncode, 0, x.stderr)
        isostream.read_certificate(os.path.join(keys, "cpp", "made-by-cpp.key_secret"))
        d = self.daemon("d", ["--curve-secret", os.path.join(keys, "server", "daemon.key_secret"),
                              "--allow-gateways", os.path.join(keys, "gateways"),
                              "--allow-subscribers", os.path.join(keys, "subscribers")])
        server = os.path.join(keys, "server", "daemon.key")
        gw = isostream.Gateway(frames=d.frames, publish=d.publish, snapshot=d.snapshot, gateway_id="py-7",
                               curve_server=server, curve_key=os.path.join(keys, "gateways", "py-7.key_secret"))
        sent = self.send_grid(gw, field(0.7))
        gw.flush(timeout=30.0)
        sub = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot, curve_server=server,
                                   curve_key=os.path.join(keys, "subscribers", "viewer.key_secret"))
        sub.sync(timeout=10.0)
        self.assert_surface_is_offline_extract(sub, sent)
        for key in (None, os.path.join(keys, "others", "stranger.key_secret")):
            kwargs = {} if key is None else dict(curve_server=server, curve_key=key)
            stranger = isostream.Subscriber(publish=d.publish, snapshot=d.snapshot, **kwargs)
            with self.assertRaises(TimeoutError):
                stranger.sync(timeout=1.5)
            stranger.close()
        gw.close()
        sub.close()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0], "-v", *sys.argv[4:]])
