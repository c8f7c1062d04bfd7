"""`bake worker`: Bazel's JSON persistent-worker protocol, driven by a scripted client.

One worker process per module (its start-up is what the worker saves); each test sends its own
requests and reads one response line per request. What is checked: responses in request order
with their ids, a failing request's exit status and error line, malformed lines, the same gates as
the CLI, the same bytes as a fresh process, and a bounded RSS over 1000 requests."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WORKER = [sys.executable, "-m", "bake", "worker", "--persistent_worker"]


class Client:
    """A scripted Bazel: writes one WorkRequest line, reads one WorkResponse line."""

    def __init__(self, cwd):
        self.proc = subprocess.Popen(WORKER, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(ROOT)})

    def send_raw(self, line: bytes):
        self.proc.stdin.write(line + b"\n")
        self.proc.stdin.flush()
        raw = self.proc.stdout.readline()
        assert raw.endswith(b"\n"), f"worker ended: {self.proc.stderr.read().decode()[-2000:]}"
        return json.loads(raw)

    def send(self, arguments, request_id=0, **extra):
        resp = self.send_raw(json.dumps({"arguments": arguments, "requestId": request_id, **extra}).encode())
        assert set(resp) == {"exitCode", "output", "requestId"}, resp
        assert resp["requestId"] == request_id, resp
        return resp

    def rss_kib(self):
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        pytest.skip("no /proc VmRSS here")

    def close(self):
        self.proc.stdin.close()
        code = self.proc.wait(timeout=60)
        self.proc.stdout.close()
        self.proc.stderr.close()
        return code


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    c = Client(tmp_path_factory.mktemp("worker"))
    yield c
    if c.proc.poll() is None:
        assert c.close() == 0  # end of stdin ends the worker cleanly


def fresh(argv, cwd):
    """The same command line as a new process: (status, stdout + stderr as a response holds them)."""
    p = subprocess.run([sys.executable, "-m", "bake", *argv], cwd=cwd, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    return p.returncode, p.stdout + p.stderr


def test_requests_are_answered_in_order_with_their_ids(worker):
    """Singleplex (id 0) and multiplex ids alike: each response carries its request's id."""
    for rid in (0, 7, 3, 12):
        r = worker.send(["info", "procedural:uniform:size=8"], rid)
        assert r["exitCode"] == 0 and "layout" in r["output"], r
    # snake_case field names (the proto's) are read too, and unknown fields ignored
    r = worker.send_raw(json.dumps({"arguments": ["schema"], "request_id": 5, "verbosity": 10,
                                    "inputs": [{"path": "x", "digest": "ab"}]}).encode())
    assert r["requestId"] == 5 and r["exitCode"] == 0 and json.loads(r["output"])["title"]


def test_a_failing_request_answers_its_error_and_the_worker_stays_up(worker, tmp_path):
    missing = tmp_path / "missing.hdr"
    r = worker.send(["info", str(missing)], 4)
    assert r["exitCode"] == 1
    assert r["output"].startswith(f"error: {missing}: ") and r["output"].count("\n") == 1, r
    r = worker.send(["convert", "procedural:sky", str(tmp_path / "o.exr"), "--size", "zero"], 5)  # usage error
    assert r["exitCode"] == 2 and r["output"].startswith("error: bake convert: "), r
    r = worker.send(["worker", "--persistent_worker"], 6)  # no worker inside the worker
    assert r["exitCode"] == 2 and "worker" in r["output"], r
    assert not list(tmp_path.iterdir())  # nothing written by the failures
    assert worker.send(["info", "procedural:uniform:size=8"], 7)["exitCode"] == 0


@pytest.mark.parametrize("line, rid, what", [
    (b"not json", 0, "not JSON"),
    (b"[1, 2]", 0, "a JSON list"),
    (b'{"arguments": ["info"], "requestId": "x"}', 0, "requestId"),
    (b'{"arguments": "info procedural:sky", "requestId": 9}', 9, "arguments"),
    (b'{"arguments": [], "inputs": [{"path": 3}], "requestId": 10}', 10, "inputs"),
    (b'{"arguments": ["info"], "requestId": 11, "sandboxDir": 5}', 11, "sandboxDir"),
    (b"\xff\xfe{}", 0, "not UTF-8"),
    (b'{"arguments": ["info", "procedural:sky"', 0, "not JSON"),  # a truncated line
], ids=["text", "list", "id", "args", "inputs", "sandbox", "bytes", "truncated"])
def test_a_malformed_line_answers_a_clean_error(worker, line, rid, what):
    r = worker.send_raw(line)
    assert r["requestId"] == rid and r["exitCode"] == 2, r
    assert r["output"].startswith("error: worker: line ") and what in r["output"] and r["output"].count("\n") == 1, r
    assert worker.send(["info", "procedural:uniform:size=8"], 1)["exitCode"] == 0  # still up


def test_requests_pass_the_same_gates(worker, tmp_path):
    """The memory budget refuses work before it starts (and a request's --memory-budget is its own);
    a named pipe as the input is refused by stat instead of hanging the worker."""
    r = worker.send(["--memory-budget", "1M", "convert", "procedural:sky", str(tmp_path / "big.exr"), "--to", "cube", "--size", "2048"], 2)
    assert r["exitCode"] == 1 and "memory" in r["output"] and r["output"].startswith("error: "), r
    r = worker.send(["convert", "procedural:sky:size=16", str(tmp_path / "ok.exr"), "--to", "cube", "--size", "8"], 3)
    assert r["exitCode"] == 0, r  # the budget was the request's only
    fifo = tmp_path / "pipe.hdr"
    os.mkfifo(fifo)
    r = worker.send(["info", str(fifo)], 4)
    assert r["exitCode"] == 1 and "named pipe" in r["output"], r


def test_input_protection_is_per_request(worker, tmp_path):
    """Within a request no write replaces an input; a later request may write over an earlier
    one's input, as a fresh process could."""
    a, b = str(tmp_path / "a.exr"), str(tmp_path / "b.exr")
    assert worker.send(["convert", "procedural:sky:size=16", a, "--to", "latlong", "--size", "16"])["exitCode"] == 0
    assert worker.send(["convert", a, b, "--to", "cube", "--size", "8"])["exitCode"] == 0
    r = worker.send(["convert", a, a, "--to", "latlong", "--size", "16"])
    assert r["exitCode"] == 1 and r["output"].startswith("error: "), r
    assert worker.send(["convert", "procedural:uniform:size=16", a, "--to", "latlong", "--size", "16"])["exitCode"] == 0


CASES = [  # (arguments, compare the output text too: no timings printed)
    (["info", "procedural:sky:size=32"], True),
    (["schema"], True),
    (["info", "missing.hdr"], True),
    (["convert", "procedural:sky:size=64", "c.exr", "--to", "cube", "--size", "16"], False),
    (["convert", "procedural:sky:size=64", "c.ktx2", "--to", "cube", "--size", "16"], False),
    (["irradiance", "procedural:sky:size=64", "i.json", "--basis", "sh2,cube", "--size", "4"], False),
    (["specular", "procedural:sky:size=64", "s.ktx2", "--size", "8", "--quality", "draft"], False),
    (["dfg", "d.json", "--size", "8", "--samples", "24"], False),
]


@pytest.mark.slow
def test_outputs_are_byte_identical_to_a_fresh_process(worker, tmp_path):
    """Each request runs in its own folder (sandboxDir) and the same command line in a new process
    in another, with the same relative names: every file is the same bytes, the exit status the
    same, and for commands that print no timings the output is the process's stdout + stderr."""
    for i, (argv, same_text) in enumerate(CASES):
        here, there = tmp_path / f"w{i}", tmp_path / f"p{i}"
        here.mkdir()
        there.mkdir()
        r = worker.send(argv, i + 1, sandboxDir=str(here))
        code, text = fresh(argv, there)
        assert r["exitCode"] == code, (argv, r, text)
        if same_text:
            assert r["output"] == text, argv
        files = sorted(p.name for p in here.iterdir())
        assert files == sorted(p.name for p in there.iterdir()), argv
        for name in files:
            assert (here / name).read_bytes() == (there / name).read_bytes(), (argv, name)


def test_nothing_printed_on_stdout_reaches_the_protocol_stream(tmp_path):
    """Python prints and native writes to file descriptor 1 while serving land on stderr; stdout
    holds the responses only."""
    script = (
        "import io, os, sys\n"
        "from bake.cli.commands import worker\n"
        "with worker._protocol_streams() as (rq, rs):\n"
        "    os.write(1, b'native noise\\n')\n"
        "    print('python noise', flush=True)\n"
        "    sys.exit(worker.serve(rq, rs))\n"
    )
    req = json.dumps({"arguments": ["info", "procedural:uniform:size=8"], "requestId": 3}) + "\n"
    p = subprocess.run([sys.executable, "-c", script], input=req.encode(), capture_output=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=tmp_path)
    assert p.returncode == 0, p.stderr.decode()
    lines = p.stdout.decode().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["requestId"] == 3, p.stdout
    assert b"native noise" in p.stderr and b"python noise" in p.stderr


def test_without_the_flag_it_runs_one_command_line(tmp_path):
    """Bazel's fallback: `bake worker @FILE` (one argument per line) is exactly `bake ARGS`."""
    args = tmp_path / "args.txt"
    args.write_text("info\nmissing.hdr\n")
    p = subprocess.run([sys.executable, "-m", "bake", "worker", f"@{args}"], cwd=tmp_path, capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    code, text = fresh(["info", "missing.hdr"], tmp_path)
    assert (p.returncode, p.stdout + p.stderr) == (code, text) and code == 1


def test_sigterm_ends_an_idle_worker(tmp_path):
    c = Client(tmp_path)
    assert c.send(["info", "procedural:uniform:size=8"])["exitCode"] == 0
    c.proc.send_signal(signal.SIGTERM)
    assert c.proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert c.proc.stdout.read() == b""  # no partial response after the last one
    c.proc.stdin.close()
    c.proc.stdout.close()
    c.proc.stderr.close()


RSS_BOUND_KIB = 4 * 1024  # 1000 requests may not grow the worker's RSS by more than 4 MiB


@pytest.mark.slow
def test_1000_requests_without_memory_growth(worker):
    """RSS after 1000 more requests minus RSS after 100 (allocator and caches warm): within
    RSS_BOUND_KIB. Measured here: +0-0.3 MiB; a new capture buffer per request (which click's
    stream cache keeps alive) was +14 MiB, i.e. one leaked `bake schema` output (30 KiB) each."""
    for i in range(100):
        assert worker.send(["schema"] if i % 2 else ["info", "procedural:uniform:size=8"], i)["exitCode"] == 0
    before = worker.rss_kib()
    for i in range(1000):
        r = worker.send(["schema"] if i % 2 else ["info", "procedural:uniform:size=8"], i)
        assert r["exitCode"] == 0
    grown = worker.rss_kib() - before
    print(f"RSS {before} KiB after 100 requests, +{grown} KiB after 1000 more")
    assert grown < RSS_BOUND_KIB, f"RSS grew by {grown} KiB over 1000 requests"
