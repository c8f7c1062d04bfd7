"""The `bake` console script: a thin client of a running `bake server`, else bake in-process.

A `bake ...` process first looks for a server (`bake server start`, bake/cli/server.py) in the
private runtime folder (see runtime_dir) and, when one answers and accepts the request, has it run
the command in a fork of its warm process (warp, bake and the kernels already loaded): this
process passes its stdin, stdout, stderr and working folder to it as file descriptors, with its
command line, environment and umask, forwards SIGINT / SIGTERM / SIGHUP to the request, and exits
with the request's status. Otherwise -- no server, `BAKE_SERVER=off`, a folder or socket that is
not this user's, a server of another interpreter, venv or code version -- it runs `bake.cli.main()`
in this process exactly as before (the same click tree, the same exit).

Only the standard library's os, sys, socket, json and struct are imported here (and nothing of
click, numpy or warp: importing bake.cli costs ~40 ms), so a request through a server costs a few
milliseconds of this process. This module lives beside bake/cli rather than in it because
importing bake.cli.<anything> runs bake/cli/__init__.py, which imports click.

    BAKE_SERVER=off      never use a server (the command runs in this process)
    BAKE_SERVER=require  fail (`error: bake server: ...`, status 1) instead of running in-process
    BAKE_SERVER_DIR      the runtime folder (default $XDG_RUNTIME_DIR/bake, else /tmp/bake-<uid>)

Protocol (one Unix stream socket per request, frames of a 4-byte big-endian length + UTF-8 JSON):
  client -> server  the request frame, with the client's fds 0, 1, 2 and its working folder
                    (SCM_RIGHTS): {"v", "op": "run", "argv", "env", "exe", "prefix", "package",
                    "umask", "stdio", "rlimits"}
  server -> client  {"ok": false, "why": ...} (refused: the client runs the command itself), or
                    from the request's process {"pid": N}, later {"exit": code}, and from the
                    server once it has reaped that process {"status": <wait status>}
  client -> server  after the request, one byte per signal the client received (the signal's
                    number); the server sends it to the request's process. End of stream from
                    the client (killed) cancels the request (SIGTERM).
"""

import os
import socket
import struct
import sys

PROTOCOL = 1
SOCKET = "server.sock"
NOT_FORWARDED = ("server", "worker")  # `bake server ...` manages the server; a worker is a long-lived process
FORWARDED_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
RLIMITS = ("RLIMIT_AS", "RLIMIT_DATA", "RLIMIT_CPU", "RLIMIT_FSIZE", "RLIMIT_NOFILE", "RLIMIT_CORE")
MAX_FRAME = 1 << 24


class Unsafe(Exception):
    """The runtime folder is not this user's private folder."""


def runtime_dir(env=None):
    """The server's private folder: $BAKE_SERVER_DIR, else $XDG_RUNTIME_DIR/bake, else
    /tmp/bake-<uid> (never the home folder)."""
    env = os.environ if env is None else env
    if env.get("BAKE_SERVER_DIR"):
        return env["BAKE_SERVER_DIR"]
    if env.get("XDG_RUNTIME_DIR"):
        return os.path.join(env["XDG_RUNTIME_DIR"], "bake")
    return f"/tmp/bake-{os.getuid()}"


def check_private(folder):
    """Raise Unsafe unless `folder` is a real folder (not a link) owned by this user that no one
    else may read, write or enter (mode 0700 or stricter)."""
    import stat

    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        raise
    if not stat.S_ISDIR(st.st_mode):
        raise Unsafe(f"{folder}: not a folder (expected a private folder of this user)")
    if st.st_uid != os.getuid():
        raise Unsafe(f"{folder}: owned by uid {st.st_uid} (expected uid {os.getuid()})")
    if st.st_mode & 0o077:
        raise Unsafe(f"{folder}: mode {stat.S_IMODE(st.st_mode):04o} (expected 0700: no access for others)")


def package_dir():
    return os.path.dirname(os.path.abspath(__file__))


def send_frame(sock, doc, fds=()):
    import json

    data = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    data = struct.pack(">I", len(data)) + data
    if fds:
        socket.send_fds(sock, [data], list(fds))
    else:
        sock.sendall(data)


def _recv_exact(sock, n):
    buf = b""
    while len(buf) < n:
        got = sock.recv(n - len(buf))
        if not got:
            return None
        buf += got
    return buf


def recv_frame(sock):
    """One frame -> its JSON value, or None at end of stream."""
    import json

    head = _recv_exact(sock, 4)
    if head is None:
        return None
    (n,) = struct.unpack(">I", head)
    if n > MAX_FRAME:
        raise ValueError(f"a frame of {n} bytes (expected at most {MAX_FRAME})")
    body = _recv_exact(sock, n)
    if body is None:
        return None
    return json.loads(body.decode("utf-8"))


def peer_uid(sock):
    """The uid of the process at the other end of a Unix socket (SO_PEERCRED: pid, uid, gid)."""
    cred = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    return struct.unpack("3i", cred)


def connect(folder=None, timeout=None):
    """A socket connected to this user's server, or None when there is none (no folder, no
    socket, nobody listening). Raises Unsafe for a folder or server that is not this user's."""
    folder = folder or runtime_dir()
    try:
        check_private(folder)
    except FileNotFoundError:
        return None
    path = os.path.join(folder, SOCKET)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    if timeout is not None:
        s.settimeout(timeout)
    try:
        s.connect(path)
    except (FileNotFoundError, ConnectionRefusedError):
        s.close()
        return None
    except OSError as exc:  # a path too long for a Unix socket, ...
        s.close()
        raise Unsafe(f"{path}: {exc.strerror or exc} (expected a server socket)") from None
    _, uid, _ = peer_uid(s)
    if uid != os.getuid():
        s.close()
        raise Unsafe(f"{path}: served by uid {uid} (expected uid {os.getuid()})")
    return s


def _stdio():
    """How this interpreter set up its text streams, so the request's process builds the same
    (encoding, errors, line buffering, write-through); None for a stream that is not there."""
    out = []
    for f in (sys.stdin, sys.stdout, sys.stderr):
        if f is None:
            out.append(None)
        else:
            out.append([getattr(f, "encoding", None), getattr(f, "errors", None),
                        bool(getattr(f, "line_buffering", False)), bool(getattr(f, "write_through", False))])
    return out


def _rlimits():
    try:
        import resource
    except ImportError:
        return {}
    out = {}
    for name in RLIMITS:
        which = getattr(resource, name, None)
        if which is not None:
            out[name] = list(resource.getrlimit(which))
    return out


def request(argv, env=None):
    """The run request of this process for `bake ARGV[1:]`."""
    umask = os.umask(0)
    os.umask(umask)
    return {"v": PROTOCOL, "op": "run", "argv": list(argv), "env": dict(os.environ if env is None else env),
            "exe": sys.executable, "prefix": sys.prefix, "package": package_dir(), "umask": umask,
            "stdio": _stdio(), "rlimits": _rlimits()}


class _Forwarder:
    """Signals received while the request runs: each is sent to the server as one byte."""

    def __init__(self, sock, server_pid):
        import signal

        self.sock, self.server_pid, self.child = sock, server_pid, None
        self.pending, self.previous = [], {}
        for name in FORWARDED_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is not None:
                self.previous[sig] = signal.signal(sig, self.on_signal)

    def on_signal(self, signum, frame):
        try:
            self.sock.send(bytes([signum]))
        except OSError:  # the server is gone: signal the request's process itself
            if self.child is not None:
                try:
                    os.kill(self.child, signum)
                except OSError:
                    pass

    def restore(self):
        import signal

        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def _exit_like(status):
    """Leave as the request's process left: its exit status, or the same signal."""
    if os.WIFSIGNALED(status):
        import signal

        sig = os.WTERMSIG(status)
        _flush()
        try:
            signal.signal(sig, signal.SIG_DFL)
        except (OSError, ValueError):  # SIGKILL, SIGSTOP: no handler to reset
            pass
        os.kill(os.getpid(), sig)
        return 128 + sig
    return os.WEXITSTATUS(status) if os.WIFEXITED(status) else 70


def forward(argv, folder=None):
    """Run `bake ARGV[1:]` in the server: -> exit status, or (None, why) when no server took it."""
    try:
        sock = connect(folder)
    except Unsafe as exc:
        return None, str(exc)
    except OSError as exc:
        return None, f"cannot connect: {exc}"
    if sock is None:
        return None, f"no server is running (socket {os.path.join(folder or runtime_dir(), SOCKET)})"
    forwarder = None
    try:
        server_pid = peer_uid(sock)[0]
        try:
            fds = [0, 1, 2]
            for fd in fds:
                os.fstat(fd)
        except OSError:
            return None, "a standard stream is closed"
        # O_PATH: a folder the user may enter but not list is still the request's working folder
        cwd = os.open(".", getattr(os, "O_PATH", os.O_RDONLY) | getattr(os, "O_DIRECTORY", 0))
        try:
            send_frame(sock, request(argv), fds + [cwd])
        finally:
            os.close(cwd)
        first = recv_frame(sock)
        if first is None:
            return None, "the server closed the connection"
        if "pid" not in first:
            return None, first.get("why", "refused")
        forwarder = _Forwarder(sock, server_pid)
        forwarder.child = first["pid"]
        code = None
        while True:
            msg = recv_frame(sock)
            if msg is None:
                break
            if "status" in msg:
                forwarder.restore()
                return _exit_like(msg["status"])
            if "exit" in msg:
                code = msg["exit"]
        # the server went away before it could report the wait status: the process's own report
        return code if code is not None else 70
    except (OSError, ValueError) as exc:
        if forwarder is None:
            return None, f"the server did not answer: {exc}"
        sys.stderr.write(f"error: bake server: the request's connection failed: {exc} (expected its exit status)\n")
        return 70
    finally:
        if forwarder is not None:
            forwarder.restore()
        sock.close()


def _flush():
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass


def main():
    argv = list(sys.argv)
    mode = os.environ.get("BAKE_SERVER", "").strip().lower()
    if mode not in ("off", "0", "no", "false") and not any(a in NOT_FORWARDED for a in argv[1:]):
        try:
            got = forward(argv)
        except KeyboardInterrupt:  # Ctrl-C before the request was handed over: as bake's own handler
            sys.stderr.write("error: interrupted\n")
            _flush()
            os._exit(130)
        if not isinstance(got, tuple):
            _flush()
            os._exit(got)
        if mode == "require":
            sys.stderr.write(f"error: bake server: {got[1]} (expected a running server: bake server start; "
                             "BAKE_SERVER=require)\n")
            _flush()
            os._exit(1)
    # no server: bake in this process, exactly as `python -m bake` runs it (bake/__main__.py)
    import runpy

    runpy.run_module("bake", run_name="__main__")


if __name__ == "__main__":
    main()
