"""`bake server` and the thin client (bake/client.py): a command through the server is the same
command as a process -- the same output bytes, stdout and stderr text, error lines and exit
statuses -- and every case where the server must not run it (code changed, server killed,
another interpreter or start-up environment, a folder that is not private) runs in-process.

Each `bake` here is a fresh client process (`python -c 'from bake.client import main; main()'`,
what the console script runs). BAKE_SERVER=require makes a client that could not use the server
fail instead of falling back, so a test knows which path ran; BAKE_SERVER=off is the process.
One server per module (its start-up, 4-10 s, is what it saves); the tests that stop, kill or
invalidate a server start their own. HOME is a temporary folder, checked empty at the end."""

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from bake import client

ROOT = Path(__file__).resolve().parents[2]
CLIENT = [sys.executable, "-P", "-c", "import sys; sys.argv[0] = 'bake'; from bake.client import main; main()"]
TIMEOUT = 600  # seconds: the machine is shared; a start-up or a first compile can be slow

pytestmark = pytest.mark.slow  # every test starts processes and servers (several seconds each)


def _cache_dir():
    from bake.runtime import cache_dir

    return str(cache_dir())  # the developer's kernel cache (warm), whatever HOME the tests set


class Env:
    """A runtime folder, a HOME and the environment of every process of one server."""

    def __init__(self, base: Path, **extra):
        self.code = _copy_of_the_code(base)  # the others' edits to the checkout must not end the server
        self.folder = Path(tempfile.mkdtemp(prefix="bks-", dir="/tmp"))  # short: a socket path is <= 107 bytes
        os.chmod(self.folder, 0o700)
        self.home = base / "home"
        self.home.mkdir(exist_ok=True)
        self.env = {**os.environ, "BAKE_SERVER_DIR": str(self.folder), "HOME": str(self.home),
                    "BAKE_CACHE_DIR": _cache_dir(), "PYTHONPATH": str(self.code), **extra}
        self.env.pop("BAKE_SERVER", None)
        self.env.pop("XDG_CACHE_HOME", None)

    def run(self, args, mode="require", cwd=None, env=None, **kw):
        e = {**self.env, "BAKE_SERVER": mode, **(env or {})}
        return subprocess.run([*CLIENT, *map(str, args)], cwd=cwd, env=e, capture_output=True, text=True,
                              timeout=TIMEOUT, **kw)

    def start(self, *extra):
        r = self.run(["server", "start", *extra], mode="auto")
        assert r.returncode == 0 and "started" in r.stdout, r.stdout + r.stderr
        return int(re.search(r"pid (\d+)", r.stdout).group(1))

    def status(self):
        r = self.run(["server", "status", "--json"], mode="auto")
        return r.returncode, json.loads(r.stdout)

    def stop(self):
        return self.run(["server", "stop"], mode="auto")

    def close(self, pid=None):
        self.stop()
        if pid is not None:
            _wait_gone(pid, 30)
        shutil.rmtree(self.folder, ignore_errors=True)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (a server started by this test process and not yet reaped) has ended
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except OSError:
        return False


def _wait_gone(pid, seconds):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    env = Env(tmp_path_factory.mktemp("server"))
    pid = env.start("--idle-timeout", "1800")
    yield env
    env.close(pid)
    if _alive(pid):
        os.kill(pid, signal.SIGKILL)
    assert sorted(p.name for p in env.home.rglob("*")) == [], "the server or a request wrote into HOME"


TIMING = re.compile(r"\b\d+\.\d+ s\b")


def _same_run(srv, tmp_path, argv, outputs):
    """Run `bake ARGV` (OUT/ marks output paths) through the server and as a process; -> both results."""
    got = {}
    for mode in ("require", "off"):
        d = tmp_path / mode
        d.mkdir()
        args = [a.replace("OUT/", "") for a in argv]  # relative to the run's folder: the same text both ways
        r = srv.run(args, mode=mode, cwd=d)
        got[mode] = (r.returncode, TIMING.sub("T s", r.stdout), TIMING.sub("T s", r.stderr),
                     {o: (d / o).read_bytes() if (d / o).exists() else None for o in outputs})
    return got


CASES = {
    "convert-exr-cube": (["convert", "procedural:sky:size=64", "OUT/c.exr", "--to", "cube", "--size", "32"], ["c.exr"]),
    "convert-hdr-hcross": (["convert", "procedural:sky:size=64", "OUT/c.hdr", "--to", "hcross", "--size", "32"],
                           ["c.hdr"]),
    "convert-ktx2": (["convert", "procedural:sky:size=64", "OUT/c.ktx2", "--to", "cube", "--size", "16"], ["c.ktx2"]),
    "irradiance-sh": (["irradiance", "procedural:sky:size=64", "OUT/i.json", "--basis", "sh2,ambient_cube"], ["i.json"]),
    "specular": (["specular", "procedural:sky:size=32", "OUT/s.ktx2", "--size", "16", "--quality", "draft"], ["s.ktx2"]),
    "dfg": (["dfg", "OUT/d.exr", "--size", "16"], ["d.exr"]),
    "info": (["info", "procedural:axes:size=16"], []),
    "info-json": (["info", "procedural:sky:size=16", "--json"], []),
    "schema": (["schema"], []),
    "help": (["convert", "--help"], []),
    "version": (["--version"], []),
    # bad input and usage: the same one error line and exit status
    "missing-input": (["convert", "nope.hdr", "OUT/x.exr", "--to", "cube"], ["x.exr"]),
    "bad-size": (["convert", "procedural:sky:size=16", "OUT/x.exr", "--size", "-3"], ["x.exr"]),
    "unknown-option": (["irradiance", "procedural:sky:size=16", "OUT/x.json", "--nope"], ["x.json"]),
    "unknown-command": (["frobnicate"], []),
    "bad-procedural": (["info", "procedural:nothing"], []),
    "output-is-input": (["convert", "OUT/in.hdr", "OUT/in.hdr"], []),
    "bad-budget": (["--memory-budget", "lots", "info", "procedural:sky:size=8"], []),
    "over-budget": (["--memory-budget", "1K", "convert", "procedural:sky:size=64", "OUT/x.exr", "--size", "64"],
                    ["x.exr"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_command_through_the_server_is_the_process(srv, tmp_path, case):
    argv, outputs = CASES[case]
    got = _same_run(srv, tmp_path, argv, outputs)
    assert got["require"] == got["off"], case
    code, out, err, files = got["off"]
    if case.startswith(("convert", "irradiance", "specular", "dfg")):
        assert code == 0 and all(v is not None for v in files.values()), err
    elif case in ("missing-input", "bad-size", "unknown-option", "unknown-command", "bad-procedural",
                  "output-is-input", "bad-budget", "over-budget"):
        assert code in (1, 2) and err.startswith("error: ") and err.count("\n") == 1, err
        assert "Traceback" not in err and all(v is None for v in files.values())


def _wait_warmed(srv, key, at_least, seconds=120):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        st = srv.status()[1]
        if st[key] >= at_least and st["warm_up_pending"] == 0:
            return st
        time.sleep(0.1)
    return srv.status()[1]


def test_a_second_convert_of_the_same_shapes_inherits_the_plan(srv, tmp_path):
    """The first convert of a pair of shapes reports its plan; the parent reads it (and the shape
    tables) from the disk cache in its idle time; a second convert of the same shapes, another
    map, runs on the inherited plan and writes the bytes of the process."""
    before = srv.status()[1]
    first = ["convert", "procedural:sky:size=1024", str(tmp_path / "first.exr"), "--to", "cube", "--size", "128"]
    r = srv.run(first)
    assert r.returncode == 0, r.stderr
    st = _wait_warmed(srv, "warmed_plans", before["warmed_plans"] + 1)
    assert st["warmed_plans"] == before["warmed_plans"] + 1, st  # 1024x512 -> 128 cube: 98304 texels, kept on disk
    assert st["warmed_plan_bytes"] > before["warmed_plan_bytes"]
    for src in ("procedural:axes:size=1024", "procedural:sky:size=1024"):
        (tmp_path / src.split(":")[1]).mkdir()
        got = _same_run(srv, tmp_path / src.split(":")[1], ["convert", src, "OUT/c.exr", "--to", "cube", "--size", "128"],
                        ["c.exr"])
        assert got["require"] == got["off"], src
        assert got["off"][0] == 0 and got["off"][3]["c.exr"] is not None
    again = _wait_warmed(srv, "warmed_plans", st["warmed_plans"])
    assert again["warmed_plans"] == st["warmed_plans"], "the same shapes were read into the parent twice"


def test_plan_keys_from_a_report_are_checked():
    from bake.cli import server

    good = ["latlong", 1, 512, 1024, "cube", 128, 2.0, 16, 11]
    assert server.plan_key(good) == ("latlong", 1, 512, 1024, "cube", 128, 2.0, 16, 11)
    assert server.plan_key([*good[:6], 2, *good[7:]])[6] == 2.0  # JSON may give 2 for 2.0
    for bad in (good[:8], [*good, 1], ["nope", *good[1:]], [*good[:4], "nope", *good[5:]], [*good[:5], "128", *good[6:]],
                [*good[:5], True, *good[6:]], "latlong", None, {"a": 1}):
        assert server.plan_key(bad) is None, bad


def test_require_means_the_server_ran_it(srv, tmp_path):
    _, before = srv.status()
    r = srv.run(["info", "procedural:uniform:size=8"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    _, after = srv.status()
    assert after["requests"] == before["requests"] + 1
    assert after["pid"] == before["pid"] and after["running"] == 0


def test_the_request_runs_in_the_clients_folder_with_its_environment_and_umask(srv, tmp_path):
    (tmp_path / "sub").mkdir()
    r = srv.run(["convert", "procedural:sky:size=16", "rel.exr", "--to", "cube", "--size", "8"], cwd=tmp_path / "sub",
                env={"BAKE_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sub" / "rel.exr").is_file()
    # umask: the file's mode is the client's umask applied, as for a process
    for mode in ("require", "off"):
        d = tmp_path / f"um-{mode}"
        d.mkdir()
        code = ("import os, subprocess, sys; os.umask(0o077); "
                f"sys.exit(subprocess.call({[*CLIENT, 'dfg', str(d / 'd.exr'), '--size', '8']!r}))")
        p = subprocess.run([sys.executable, "-c", code], env={**srv.env, "BAKE_SERVER": mode}, capture_output=True,
                           text=True, timeout=TIMEOUT)
        assert p.returncode == 0, p.stderr
        assert (d / "d.exr").stat().st_mode & 0o777 == 0o600, mode
    # the environment: a bad BAKE_THREADS is the same error through the server
    got = [srv.run(["convert", "procedural:sky:size=16", str(tmp_path / "t.exr"), "--to", "cube", "--size", "8"], mode=m,
                   env={"BAKE_THREADS": "many"}) for m in ("require", "off")]
    assert (got[0].returncode, got[0].stderr) == (got[1].returncode, got[1].stderr)
    assert got[0].returncode == 1 and "BAKE_THREADS" in got[0].stderr


def test_stdout_to_a_pipe_and_a_closed_reader(srv, tmp_path):
    """`bake schema | head -1`: the request writes into the client's own pipe."""
    for mode in ("require", "off"):
        p = subprocess.run(f"{' '.join(map(repr, CLIENT))} schema | head -c 20", shell=True, capture_output=True,
                           text=True, env={**srv.env, "BAKE_SERVER": mode}, timeout=TIMEOUT)
        assert p.stdout == subprocess.run([*CLIENT, "schema"], env={**srv.env, "BAKE_SERVER": "off"},
                                          capture_output=True, text=True, timeout=TIMEOUT).stdout[:20]
        assert "Traceback" not in p.stderr, p.stderr


CONFIG = """[bake]
name = "tty"
output_dir = "out"

[sources.sky]
input = "procedural:uniform:size=16"

[products.conv]
type = "convert"
source = "sky"
to = "latlong"
size = 8
output = "conv.exr"
"""


def _on_a_pty(argv, env, cwd):
    """(exit status, what the command wrote on its stderr) with stderr a pseudo-terminal."""
    import pty

    master, slave = pty.openpty()
    try:
        p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=slave, env=env, cwd=cwd)
        os.close(slave)
        text = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # EIO: every writer has closed it
                break
            if not chunk:
                break
            text += chunk
        p.wait(timeout=TIMEOUT)
    finally:
        os.close(master)
    return p.returncode, text.decode("utf-8", "replace")


def test_a_terminal_stays_a_terminal(srv, tmp_path):
    """The request's stderr is the client's own fd: on a pty the progress is the terminal kind (no
    plain `N node(s) to compute` line), on a pipe the plain lines -- as for the process."""
    (tmp_path / "c.toml").write_text(CONFIG)
    for mode in ("require", "off"):
        code, text = _on_a_pty([*CLIENT, "run", "c.toml"], {**srv.env, "BAKE_SERVER": mode}, tmp_path)
        assert code == 0, text
        assert "node(s) to compute" not in text, (mode, text)
        r = srv.run(["run", "c.toml"], mode=mode, cwd=tmp_path)
        assert r.returncode == 0 and "node(s) to compute" in r.stderr, (mode, r.stderr)


def _slow(tmp_path):
    # ~4 s on two idle cores, many short launches (a signal is handled between two of them)
    return ["specular", "procedural:sky:size=512", str(tmp_path / "slow.exr"), "--size", "512", "--quality", "production"]


def _wait_running(srv, n, seconds=120):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if srv.status()[1]["running"] >= n:
            return True
        time.sleep(0.05)
    return False


def test_two_clients_at_once(srv, tmp_path):
    slow = subprocess.Popen([*CLIENT, *_slow(tmp_path)], env={**srv.env, "BAKE_SERVER": "require"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_running(srv, 1), "the slow request never ran"
        quick = srv.run(["irradiance", "procedural:sky:size=32", str(tmp_path / "q.json"), "--basis", "sh2"])
        assert quick.returncode == 0, quick.stderr
        assert slow.poll() is None, "the slow request ended before the quick one: nothing ran at the same time"
        out, err = slow.communicate(timeout=TIMEOUT)
        assert slow.returncode == 0, err
    finally:
        if slow.poll() is None:
            slow.kill()
    off = srv.run(["irradiance", "procedural:sky:size=32", str(tmp_path / "q_off.json"), "--basis", "sh2"], mode="off")
    assert (tmp_path / "q.json").read_bytes() == (tmp_path / "q_off.json").read_bytes(), off.stderr


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_client_cancels_the_request(srv, tmp_path, sig, code):
    p = subprocess.Popen([*CLIENT, *_slow(tmp_path)], env={**srv.env, "BAKE_SERVER": "require"},
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_running(srv, 1)
        time.sleep(0.5)  # into the work
        p.send_signal(sig)
        out, err = p.communicate(timeout=TIMEOUT)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == code, err
    assert err.strip().splitlines()[-1] == "error: interrupted", err
    assert not (tmp_path / "slow.exr").exists()
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == [], "a temporary file was left"
    t0 = time.monotonic()
    while srv.status()[1]["running"] and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    assert srv.status()[1]["running"] == 0


def test_a_killed_client_cancels_its_request(srv, tmp_path):
    p = subprocess.Popen([*CLIENT, *_slow(tmp_path)], env={**srv.env, "BAKE_SERVER": "require"},
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _wait_running(srv, 1)
    p.kill()
    p.wait()
    t0 = time.monotonic()
    while srv.status()[1]["running"] and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    assert srv.status()[1]["running"] == 0, "the request went on after its client was killed"
    assert not (tmp_path / "slow.exr").exists()
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []


# ------------------------------------------------------------------------------ the protocol
def _raw_request(srv, **changes):
    """Send a run request of this test process's own making; -> the server's first answer."""
    s = client.connect(str(srv.folder))
    assert s is not None
    with s:
        doc = client.request(["bake", "info", "procedural:uniform:size=8"], env={**srv.env, "BAKE_SERVER": "require"})
        doc["package"] = str(srv.code / "bake")  # this test process imports the checkout, the server the copy
        doc.update(changes)
        cwd = os.open(".", os.O_RDONLY)
        try:
            client.send_frame(s, doc, [0, 1, 2, cwd])
        finally:
            os.close(cwd)
        first = client.recv_frame(s)
        if "pid" in first:
            while True:
                msg = client.recv_frame(s)
                if msg is None or "status" in msg:
                    break
        return first


def test_another_interpreter_or_venv_is_refused(srv):
    assert "exe" in _raw_request(srv, exe="/usr/bin/false")["why"]
    assert "prefix" in _raw_request(srv, prefix="/elsewhere")["why"]
    assert "package" in _raw_request(srv, package="/elsewhere/bake")["why"]
    assert "protocol" in _raw_request(srv, v=99)["why"]
    assert "pid" in _raw_request(srv)  # and the unchanged request runs


def test_a_startup_variable_that_differs_is_refused_and_runs_in_process(srv, tmp_path):
    other = str(tmp_path / "other-cache")
    r = srv.run(["info", "procedural:uniform:size=8"], env={"BAKE_CACHE_DIR": other})
    assert r.returncode == 1 and "BAKE_CACHE_DIR" in r.stderr and r.stderr.startswith("error: bake server: "), r.stderr
    r = srv.run(["info", "procedural:uniform:size=8"], mode="auto", env={"BAKE_CACHE_DIR": other})
    assert r.returncode == 0 and "layout" in r.stdout, r.stderr
    r = srv.run(["info", "procedural:uniform:size=8"], env={"OMP_NUM_THREADS": "1"})  # native, unset for the server
    assert r.returncode == 1 and "OMP_NUM_THREADS" in r.stderr, r.stderr


def test_a_folder_that_is_not_private_is_not_used(tmp_path):
    env = Env(tmp_path)
    try:
        os.chmod(env.folder, 0o755)
        r = env.run(["info", "procedural:uniform:size=8"])
        assert r.returncode == 1 and "0755" in r.stderr, r.stderr
        r = env.run(["info", "procedural:uniform:size=8"], mode="auto")
        assert r.returncode == 0, r.stderr
        r = env.run(["server", "start"], mode="auto")
        assert r.returncode == 1 and r.stderr.startswith("error: ") and "0755" in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1
    finally:
        shutil.rmtree(env.folder, ignore_errors=True)


# ------------------------------------------------------------------------------ life cycle
def test_status_stop_and_idle_timeout_leave_nothing_in_home(tmp_path):
    env = Env(tmp_path)
    try:
        r = env.run(["server", "status"], mode="auto")
        assert r.returncode == 3 and "not running" in r.stdout
        pid = env.start("--idle-timeout", "10")
        assert (env.folder / client.SOCKET).stat().st_mode & 0o077 == 0
        assert env.run(["dfg", str(tmp_path / "d.exr"), "--size", "8"]).returncode == 0
        t0 = time.monotonic()
        assert _wait_gone(pid, 120), "the idle server did not end"
        assert time.monotonic() - t0 > 8, "the server ended before its idle timeout"
        assert not (env.folder / client.SOCKET).exists()
        assert env.run(["server", "status"], mode="auto").returncode == 3
        # start again, stop explicitly
        pid = env.start()
        again = env.run(["server", "start"], mode="auto")
        assert again.returncode == 0 and "already running" in again.stdout
        code, st = env.status()
        assert code == 0 and st["pid"] == pid and st["idle_timeout"] == 900
        r = env.stop()
        assert r.returncode == 0 and f"stopped (pid {pid})" in r.stdout, r.stdout + r.stderr
        assert not _alive(pid) and not (env.folder / client.SOCKET).exists()
        assert env.stop().stdout.strip() == "bake server: not running"
        assert sorted(p.name for p in env.home.rglob("*")) == []
    finally:
        env.close()


def test_a_killed_server_falls_back_to_the_process(tmp_path):
    env = Env(tmp_path)
    try:
        pid = env.start()
        os.kill(pid, signal.SIGKILL)
        assert _wait_gone(pid, 30)
        assert (env.folder / client.SOCKET).exists()  # stale: nobody listens
        r = env.run(["dfg", str(tmp_path / "d.exr"), "--size", "8"], mode="auto")
        assert r.returncode == 0 and (tmp_path / "d.exr").is_file(), r.stderr
        r = env.run(["info", "procedural:uniform:size=8"])
        assert r.returncode == 1 and "no server is running" in r.stderr, r.stderr
        assert env.run(["server", "status"], mode="auto").returncode == 3
        pid = env.start()  # a new server replaces the stale socket
        assert env.run(["info", "procedural:uniform:size=8"]).returncode == 0
        env.close(pid)
    finally:
        shutil.rmtree(env.folder, ignore_errors=True)


def test_sigterm_stops_the_server_and_removes_its_socket(tmp_path):
    env = Env(tmp_path)
    try:
        pid = env.start("--idle-timeout", "0")  # never idle out: only the signal can end it
        os.kill(pid, signal.SIGTERM)
        assert _wait_gone(pid, 30), "SIGTERM did not end the server"
        assert not (env.folder / client.SOCKET).exists()
        assert (env.folder / "server.log").read_text().strip().splitlines()[-1].endswith("stopped: signal SIGTERM")
        assert (env.folder / "server.log").stat().st_mode & 0o077 == 0
    finally:
        env.close()


def _copy_of_the_code(tmp_path):
    """bake/ with kernels/ inside it (as bake.kernels), importable through PYTHONPATH: each server
    of these tests runs a copy of the code taken when its test starts."""
    dst = tmp_path / "code"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "bake", dst / "bake", ignore=ignore)
    shutil.copytree(ROOT / "kernels", dst / "bake" / "kernels", ignore=ignore)
    return dst


@pytest.mark.parametrize("edit", ["edit a module", "add a module", "edit a kernel"])
def test_a_code_change_falls_back_and_ends_the_server(tmp_path, edit):
    env = Env(tmp_path)
    code = env.code
    try:
        pid = env.start()
        _, st = env.status()
        assert st["package"] == str(code / "bake")
        ok = env.run(["info", "procedural:uniform:size=8"])
        assert ok.returncode == 0, ok.stderr
        time.sleep(0.05)
        if edit == "edit a module":
            p = code / "bake" / "writers" / "image.py"
            p.write_text(p.read_text() + "\n# edited\n")
        elif edit == "add a module":
            (code / "bake" / "products" / "new_module.py").write_text("X = 1\n")
        else:
            p = code / "bake" / "kernels" / "sh.py"
            p.write_text(p.read_text() + "\n# edited\n")
        r = env.run(["info", "procedural:uniform:size=8"])
        assert r.returncode == 1 and "the code changed" in r.stderr, r.stderr
        assert _wait_gone(pid, 30), "a server whose code changed went on"
        r = env.run(["info", "procedural:uniform:size=8"], mode="auto")
        assert r.returncode == 0 and r.stdout == ok.stdout, r.stderr
    finally:
        env.close()


def test_the_console_script_is_the_client():
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["bake"] == "bake.client:main"


def test_the_client_imports_only_the_standard_library():
    code = ("import sys; before = set(sys.modules); import bake.client; "
            "print(sorted(m for m in set(sys.modules) - before if not m.startswith('_')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    mods = json.loads(out.replace("'", '"'))
    assert [m for m in mods if m not in ("bake", "bake.client") and m.split(".")[0] not in sys.stdlib_module_names] == []


def test_no_server_costs_the_process_nothing_but_a_connect(tmp_path):
    """BAKE_SERVER unset and no server: the command runs in-process (the same output as off)."""
    env = Env(tmp_path)
    try:
        a = env.run(["info", "procedural:sky:size=8", "--json"], mode="auto")
        b = env.run(["info", "procedural:sky:size=8", "--json"], mode="off")
        assert a.returncode == b.returncode == 0 and a.stdout == b.stdout and a.stderr == b.stderr
        assert list(env.folder.iterdir()) == []  # the client creates nothing
    finally:
        shutil.rmtree(env.folder, ignore_errors=True)


def test_unix_socket_peer_check():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    with a, b:
        pid, uid, _ = client.peer_uid(a)
        assert (pid, uid) == (os.getpid(), os.getuid())
