#!/usr/bin/python3
"""An independent Clone subscriber, written from docs/PROTOCOL.md alone:
pyzmq, the schema compiled by protoc, and nothing of ours but the programs.

It runs the real isostreamd and `isostream gateway` (a drifting field with
10 % dropouts), follows the surface with two subscribers of its own (one
from the start, one that joins while frames stream) and checks what the
protocol document promises a subscriber:

  * every message is [topic][Header][payload] with schema 1; a brick's topic
    is M/00/ and the 21 octal Morton digits of its coordinates;
  * a snapshot is GridInfo, bricks with seq 0, then SnapshotEnd counting them;
    deltas carry seq last+1, last+2, ... within the epoch (a gap, or a
    heartbeat ahead of us, means resync with a fresh DEALER);
  * a brick's arrays fit together (whole floats, indices into its vertices,
    one key per vertex, flags empty or one byte per vertex, bit 0 only),
    normals are unit or all zero, and a vertex lies on the grid edge its key
    names (p0 * 3 + axis, p0 = x + nx * (y + ny * z));
  * a vertex on a brick face has the same key, position and normal bytes in
    both bricks, and the union of the bricks merged by key is one extraction
    of the final grid: the same triangles and normals as an offline
    `isostream extract` of the grid the gateway last sent;
  * flag bit 0 is set exactly when an endpoint of the vertex's edge is not
    measured in that grid (a dropout, estimated by the daemon).

The protocol parts are in wire_peers.py, shared with gateway_client.py.

Usage: clone_client.py ISOSTREAMD ISOSTREAM PROTO_FILE WORKDIR
Exit 77 (skipped) when pyzmq or python protobuf is missing.
"""
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import wire_peers as wp  # noqa: E402  (exits 77 without pyzmq or python protobuf)
from wire_peers import check  # noqa: E402


def main():
    with wp.Run(sys.argv) as run:
        # Spatial estimation only: sample histories are not in the grid sent,
        # so an offline extraction of it reproduces the daemon without them.
        run.start_daemon(["--field", "six-peaks", "--n", "40", "--iso", "0", "--brick", "8", "--tick-ms", "5",
                          "--history-frames", "0"])
        run.subscriber("early")
        final = run.path("final.nrrd")
        gateway = subprocess.Popen(
            [run.isostream, "gateway", "--field", "six-peaks", "--n", "40", "--evolve", "drift", "--dropout", "0.1",
             "--box", "8", "--rate", "500", "--count", "400", "--connect", run.ipc("f"), "--publish", run.ipc("p"),
             "--snapshot", run.ipc("s"), "--id", "gw", "--seed", "7", "--save-grid", final],
            stdout=open(run.path("gateway.out"), "w"), stderr=subprocess.STDOUT)
        time.sleep(0.4)
        run.subscriber("late")
        rc = gateway.wait(120)
        check(rc == 0, f"gateway exit {rc}: " + open(run.path("gateway.out")).read())
        run.finish_subscribers()  # frames are all applied: the gateway exits when each is acknowledged

        offline = run.offline_extract(final, 0)
        values = wp.read_nrrd_floats(final)
        for s in run.subs:
            nv, nt, flagged = wp.compare_with_offline(s, offline, values)
            check(flagged > 0, f"{s.name}: no vertex flagged at 10 % dropouts")
            print(f"{s.name}: {s.snapshots} snapshot(s), {s.deltas} deltas, {s.resyncs} resyncs; "
                  f"{len(s.bricks)} bricks merged to {nv} vertices ({flagged} flagged), {nt} triangles "
                  "= the offline extract")
        check(run.subs[0].deltas > 50, f"the early subscriber applied only {run.subs[0].deltas} deltas")


if __name__ == "__main__":
    main()
