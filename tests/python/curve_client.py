#!/usr/bin/python3
"""An independent CURVE client: pyzmq + zmq.auth certificates + the schema
compiled by protoc, nothing of ours but the daemon and the .proto file.

Checks, against a real isostreamd with CURVE on:
  * pyzmq's zmq.auth.load_certificate reads the certificates `isostream
    keygen` writes (the daemon's), and the daemon reads certificates
    zmq.auth.create_certificates writes (the client's, in its allowlist);
  * a pyzmq DEALER with those keys gets a whole snapshot: GridInfo, every
    brick, SnapshotEnd whose count matches;
  * a pyzmq client with a key the daemon does not know gets nothing.

Usage: curve_client.py ISOSTREAMD ISOSTREAM PROTO_FILE WORKDIR
Exit 77 (skipped) when pyzmq or python protobuf is missing.
"""
import os
import shutil
import subprocess
import sys
import tempfile
import time

try:
    import zmq
    import zmq.auth
    import google.protobuf  # noqa: F401
except ImportError as e:
    print(f"skipped: {e} (install python3-zmq python3-protobuf)")
    sys.exit(77)


def fail(msg):
    print("FAIL:", msg)
    sys.exit(1)


def main():
    isostreamd, isostream, proto_file, work = sys.argv[1:5]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    keys = os.path.join(work, "keys")
    subscribers = os.path.join(work, "subscribers")
    os.makedirs(keys)
    os.makedirs(subscribers)

    # The daemon's key by our keygen; the client's by pyzmq.
    subprocess.run([isostream, "keygen", keys, "server"], check=True, stdout=subprocess.DEVNULL)
    server_public, server_secret = zmq.auth.load_certificate(os.path.join(keys, "server.key"))
    if server_secret is not None:
        fail("the public certificate carries a secret")
    _, secret_too = zmq.auth.load_certificate(os.path.join(keys, "server.key_secret"))
    if secret_too is None:
        fail("pyzmq found no secret key in server.key_secret")
    pub_file, secret_file = zmq.auth.create_certificates(keys, "pyclient")
    shutil.copy(pub_file, subscribers)
    client_public, client_secret = zmq.auth.load_certificate(secret_file)
    zmq.auth.create_certificates(keys, "outsider")  # not in any allowlist
    outsider_public, outsider_secret = zmq.auth.load_certificate(os.path.join(keys, "outsider.key_secret"))

    # The schema, compiled here by protoc: the client knows only the .proto.
    gen = tempfile.mkdtemp(prefix="isostream_pb_")
    subprocess.run(["protoc", f"--proto_path={os.path.dirname(proto_file)}", f"--python_out={gen}",
                    os.path.basename(proto_file)], check=True)
    sys.path.insert(0, gen)
    import isostream_pb2 as pb  # noqa: E402

    # ipc paths are limited to 107 bytes, and a build folder can be deep: sockets get a short folder
    sockets = tempfile.mkdtemp(prefix="isocurve")
    ipc = lambda name: f"ipc://{sockets}/{name}"  # noqa: E731
    daemon = subprocess.Popen(
        [isostreamd, "--field", "six-peaks", "--n", "24", "--brick", "8", "--frames", ipc("f"),
         "--publish", ipc("p"), "--snapshot", ipc("s"), "--metrics", "", "--log-level", "warn",
         "--curve-secret", os.path.join(keys, "server.key_secret"), "--allow-subscribers", subscribers],
        stdout=open(os.path.join(work, "daemon.out"), "w"), stderr=subprocess.STDOUT)
    try:
        ctx = zmq.Context()

        def ask_snapshot(public, secret, timeout_s):
            s = ctx.socket(zmq.DEALER)
            s.linger = 0
            s.curve_serverkey = server_public
            s.curve_publickey = public
            s.curve_secretkey = secret
            s.connect(ipc("s"))
            header = pb.Header(schema=1, kind=pb.KIND_SNAPSHOT_REQUEST).SerializeToString()
            s.send_multipart([b"ICANHAZ", header, pb.SnapshotRequest().SerializeToString()])
            got = {"info": None, "bricks": 0, "end": None}
            deadline = time.time() + timeout_s
            while time.time() < deadline and got["end"] is None:
                if not s.poll(200):
                    continue
                parts = s.recv_multipart()
                if len(parts) != 3:
                    fail(f"a message of {len(parts)} parts")
                h = pb.Header()
                h.ParseFromString(parts[1])
                if h.kind == pb.KIND_GRID_INFO:
                    got["info"] = pb.GridInfo.FromString(parts[2])
                elif h.kind == pb.KIND_BRICK:
                    b = pb.BrickMesh.FromString(parts[2])
                    if len(b.positions_f32le) % 12:
                        fail("a brick's positions are not whole float triples")
                    got["bricks"] += 1
                elif h.kind == pb.KIND_SNAPSHOT_END:
                    got["end"] = pb.SnapshotEnd.FromString(parts[2])
                elif h.kind == pb.KIND_REQUEST_ERROR:
                    fail("request refused: " + pb.RequestError.FromString(parts[2]).error)
            s.close()
            return got

        # The daemon needs a moment to bind; the DEALER reconnects meanwhile.
        got = ask_snapshot(client_public, client_secret, 20)
        if got["end"] is None or got["info"] is None:
            fail("no whole snapshot within 20 s; daemon log:\n" + open(os.path.join(work, "daemon.out")).read())
        if list(got["info"].dims) != [24, 24, 24]:
            fail(f"GridInfo dims {list(got['info'].dims)}")
        if got["bricks"] == 0 or got["bricks"] != got["end"].bricks:
            fail(f"{got['bricks']} bricks received, SnapshotEnd says {got['end'].bricks}")
        print(f"pyzmq CURVE client: snapshot of {got['bricks']} bricks, epoch {got['end'].epoch}")

        refused = ask_snapshot(outsider_public, outsider_secret, 2)
        if refused["info"] is not None or refused["bricks"] or refused["end"] is not None:
            fail("a key in no allowlist received data")
        print("pyzmq client with an unknown key: nothing received")
    finally:
        daemon.terminate()
        try:
            rc = daemon.wait(10)
        except subprocess.TimeoutExpired:
            daemon.kill()
            fail("the daemon did not stop on SIGTERM")
        shutil.rmtree(gen, ignore_errors=True)
        shutil.rmtree(sockets, ignore_errors=True)
    if rc != 0:
        fail(f"daemon exit {rc}")
    shutil.rmtree(work, ignore_errors=True)
    print("ok")


if __name__ == "__main__":
    main()
