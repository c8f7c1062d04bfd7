#!/usr/bin/env python3
"""A tiny build-system client for `bake worker`: bake N assets through one persistent worker.

    python examples/worker/client.py OUT_DIR [IN ...] [--bake PATH] [--size N]

Each IN (default: three built-in procedural environments) becomes OUT_DIR/<name>_cube.ktx2 and
OUT_DIR/<name>_sh.json. The client starts `bake worker --persistent_worker` once, writes one
WorkRequest JSON line per command to its stdin, reads one WorkResponse line per request from its
stdout (in request order), and prints each command's exit status and output. A failing request
does not stop the worker; the client exits 1 if any request failed. Closing stdin ends the worker.
It is the protocol Bazel speaks (docs/worker.md), with nothing but the standard library.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time


class Worker:
    def __init__(self, bake):
        self.proc = subprocess.Popen([*bake, "worker", "--persistent_worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE)  # the worker's stderr is its log: left on ours
        self.next_id = 1

    def run(self, arguments, inputs=()):
        """One request -> (exit status, output). requestId != 0: a multiplex id, echoed back."""
        rid, self.next_id = self.next_id, self.next_id + 1
        req = {"arguments": list(arguments), "inputs": [{"path": p, "digest": ""} for p in inputs], "requestId": rid}
        self.proc.stdin.write((json.dumps(req) + "\n").encode())
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"error: bake worker ended (status {self.proc.wait()})")
        resp = json.loads(line)
        assert resp["requestId"] == rid, (resp, rid)
        return resp.get("exitCode", 0), resp.get("output", "")

    def close(self):
        self.proc.stdin.close()
        return self.proc.wait()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("inputs", nargs="*", default=["procedural:sky", "procedural:direction", "procedural:axes"])
    ap.add_argument("--bake", default=shutil.which("bake") or "bake", help="the bake executable")
    ap.add_argument("--size", type=int, default=128, help="cube size of the specular chain")
    a = ap.parse_args()
    os.makedirs(a.out_dir, exist_ok=True)
    w = Worker([a.bake])
    failed = 0
    t0 = time.perf_counter()
    for src in a.inputs:
        name = os.path.splitext(os.path.basename(src))[0].replace("procedural:", "").replace(":", "_")
        files = [] if src.startswith("procedural:") else [src]
        for argv in (["specular", src, os.path.join(a.out_dir, f"{name}_cube.ktx2"), "--size", str(a.size)],
                     ["irradiance", src, os.path.join(a.out_dir, f"{name}_sh.json"), "--basis", "sh2"]):
            t = time.perf_counter()
            code, output = w.run(argv, files)
            failed += code != 0
            print(f"[{code}] {' '.join(argv[:2])} ({time.perf_counter() - t:.2f} s): {output.strip()}")
    status = w.close()
    print(f"{len(a.inputs)} asset(s) in {time.perf_counter() - t0:.2f} s through one worker "
          f"(worker exit status {status}); {failed} request(s) failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
