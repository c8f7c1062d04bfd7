"""The bake server: a warm process that runs `bake ...` command lines for thin clients
(bake/client.py), one forked process per request.

Start-up (`serve`): take the folder's lock, snapshot the code (a stat of every file and folder of
bake/ and kernels/ and of the folders on sys.path), then import bake.cli, every module of bake/
and kernels/ (the command modules, products, writers, kernels) and initialise warp -- recording
which environment variables that start-up read -- and listen on <folder>/server.sock (mode 0600 in
a 0700 folder). The parent never runs a command and starts no thread, so it can fork safely.

A request (the client's frame, with its fds 0, 1, 2 and working folder):
  - is refused (the client then runs the command itself, exactly as without a server) when its
    peer is another uid, when its interpreter (sys.executable, sys.prefix) or bake package folder
    differ from the server's, when a variable that the start-up read (or one read by the native
    libraries at load: LD_*, PYTHON*, LC_*, LANG, OCIO, OIIO_*, OPENBLAS_*, OMP_*, ...) has another
    value in the client's environment, or when the code changed since the start (then the server
    also ends: every later request would be refused too);
  - else is forked: the child puts the client's fds on 0, 1, 2 (so output goes straight to the
    client's terminal, pipe or file, byte for byte, and isatty() is the client's), changes to its
    folder, takes its whole environment, umask and resource limits, rebuilds sys.stdin / stdout /
    stderr as the client's interpreter built them, sets sys.argv, resets the signal handlers to
    an interpreter's defaults and runs `bake.cli.main(argv)` as the console script would, then
    reports {"exit": code} and leaves with os._exit;
  - the parent relays each byte the client sends (a signal it received) to the child with
    os.kill -- the child is not yet reaped, so its pid cannot have been reused -- sends SIGTERM
    to it when the client disappears, and once it has reaped it sends the wait status.
Idle (no request running) for --idle-timeout seconds, or `bake server stop`, ends the server; it
removes its socket. The log (what native libraries print, and why the server ended) is
<folder>/server.log.
"""

import errno
import fcntl
import json
import os
import selectors
import signal
import socket
import sys
import time

from bake import client as proto

LOCK = "server.lock"
LOG = "server.log"
NATIVE_ENV = ("LD_", "PYTHON", "LC_", "LANG", "OCIO", "OIIO_", "OPENIMAGEIO_", "OPENBLAS_", "OMP_", "MKL_",
              "GOTO_", "WARP_", "CUDA_", "LLVM_")  # read by native code at load (not through os.environ)
HANDSHAKE_SECONDS = 5.0  # a client that connects must send its request within this


# ------------------------------------------------------------------------------ code snapshot
def code_roots():
    """The folders whose files are the server's code: bake/ and kernels/ (as bake.kernels)."""
    here = proto.package_dir()
    roots = [here]
    kernels = os.path.join(os.path.dirname(here), "kernels")
    if os.path.isdir(kernels):
        roots.append(kernels)
    return roots


def snapshot():
    """{path: stat key} of every file and folder below the code roots (not __pycache__), and of
    every folder on sys.path (an install or uninstall changes its mtime)."""
    out = {}

    def key(st):
        return (st.st_size, st.st_ino, st.st_mtime_ns, st.st_ctime_ns)

    def walk(folder):
        try:
            out[folder] = key(os.stat(folder))
            with os.scandir(folder) as it:
                entries = list(it)
        except OSError:
            out[folder] = None
            return
        for e in entries:
            if e.name == "__pycache__":
                continue
            if e.is_dir(follow_symlinks=False):
                walk(e.path)
            else:
                try:
                    out[e.path] = key(e.stat())
                except OSError:
                    out[e.path] = None

    for root in code_roots():
        walk(root)
    for p in sys.path:
        if p and os.path.isdir(p) and p not in out:
            try:
                out[p] = key(os.stat(p))
            except OSError:
                pass
    return out


def changed(before):
    """The first path whose stat differs from the snapshot `before` (a new file in a folder changes
    the folder's), or None."""
    now = snapshot()
    for path in sorted(set(before) | set(now)):
        if before.get(path, "-") != now.get(path, "-"):
            return path
    return None


# ------------------------------------------------------------------------------ start-up
class _Recorder:
    """The environment variables read through os.environ while it is active."""

    def __init__(self):
        self.read = set()
        self._orig = None

    def __enter__(self):
        cls = type(os.environ)
        self._orig = cls.__getitem__
        orig, read = self._orig, self.read

        def getitem(env, key):
            if isinstance(key, str):  # os.environb shares the class
                read.add(key)
            return orig(env, key)

        cls.__getitem__ = getitem
        return self

    def __exit__(self, *exc):
        type(os.environ).__getitem__ = self._orig


def preload():
    """Import everything a command may use and initialise warp; -> the variables it read."""
    import importlib
    import pkgutil

    with _Recorder() as rec:
        import bake.cli  # noqa: F401
        from bake import kernels, runtime

        runtime.warp()
        for path, prefix in ((proto.package_dir(), "bake."), (kernels.__path__[0], "bake.kernels.")):
            for info in pkgutil.walk_packages([path], prefix):
                if info.name.endswith(".__main__") or info.name == "bake.cli.server":
                    continue
                try:
                    importlib.import_module(info.name)
                except Exception as exc:  # noqa: BLE001 - a module that fails here fails in the request too
                    print(f"bake server: preload {info.name}: {type(exc).__name__}: {exc}", file=sys.stderr)
        for name in third_party_imports():
            try:
                importlib.import_module(name)
            except Exception as exc:  # noqa: BLE001 - optional extras that are not installed, ...
                print(f"bake server: preload {name}: {type(exc).__name__}: {exc}", file=sys.stderr)
        install_recorders()
    return rec.read


# Imported by bake inside functions but not preloaded: the optional Dask extra (its import is
# heavy and a batch on a cluster is no per-asset call), matplotlib (the report's plots: its import
# reads its configuration and may write a font cache below HOME), the optional denoiser.
NOT_PRELOADED = ("dask", "distributed", "matplotlib", "pyoidn")


def third_party_imports():
    """The modules outside bake and the standard library that bake's sources import anywhere
    (inside functions too: OpenImageIO, scipy, zstandard, ...), read from the sources (ast), that
    are installed; so that a request does not import them (OpenImageIO alone is ~60 ms)."""
    import ast
    import importlib.util

    names = set()
    for root in code_roots():
        for folder, dirs, files in os.walk(root):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            for f in files:
                if not f.endswith(".py"):
                    continue
                try:
                    with open(os.path.join(folder, f), "rb") as fh:
                        tree = ast.parse(fh.read())
                except (OSError, SyntaxError, ValueError):
                    continue
                for node in ast.walk(tree):
                    if isinstance(node, ast.Import):
                        names.update(a.name for a in node.names)
                    elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                        names.add(node.module)
    out = []
    for n in sorted(names):
        top = n.split(".")[0]
        if top == "bake" or top in sys.stdlib_module_names or any(n == x or n.startswith(x + ".")
                                                                   for x in NOT_PRELOADED):
            continue
        try:
            if importlib.util.find_spec(top) is None:
                continue
        except (ImportError, ValueError):
            continue
        out.append(n)
    return out


# ------------------------------------------------------------------------------ kernel warm-up
# Kernels are built by factories per layout, lobe or basis (the make_* functions of bake.kernels
# modules, memoized there), and warp hashes and loads a module on its first launch: 0.1-0.25 s
# of a request's CPU. The parent cannot run commands (side effects, threads), so a request's
# process reports which factories it called and which module-level kernels it loaded, and the
# parent then makes the same calls and loads the same modules (from the kernel cache the request
# just filled): later requests inherit them built and loaded.
_made = []  # in a request's process: [module, factory, args, kwargs] of each factory call
REPORT_BYTES = 32768  # at most this much of a report (a pipe holds 64 KiB: the child never blocks)


def _simple(x):
    if isinstance(x, (str, int, float, bool)) or x is None:
        return True
    if isinstance(x, (list, tuple)):
        return all(_simple(v) for v in x)
    if isinstance(x, dict):
        return all(isinstance(k, str) and _simple(v) for k, v in x.items())
    return False


def _kernel_modules():
    return [m for name, m in sorted(sys.modules.items()) if name.startswith("bake.kernels.") and m is not None]


def install_recorders():
    """Wrap every kernel factory (a function named make_* defined in a bake.kernels module) so
    that its calls are recorded in _made."""
    import functools

    for mod in _kernel_modules():
        for name, f in list(vars(mod).items()):
            if not (name.startswith("make_") and callable(f) and getattr(f, "__module__", None) == mod.__name__):
                continue

            def recording(*args, __f=f, __where=(mod.__name__, name), **kwargs):
                if _simple(args) and _simple(kwargs):
                    _made.append([__where[0], __where[1], list(args), kwargs])
                return __f(*args, **kwargs)

            functools.update_wrapper(recording, f)
            recording._bake_factory = f
            setattr(mod, name, recording)


def _global_kernels():
    """{warp module name: module} of the module-level kernels of bake.kernels."""
    from bake import runtime

    wp = runtime.warp()
    out = {}
    for mod in _kernel_modules():
        for v in vars(mod).values():
            if isinstance(v, wp.Kernel):
                out[v.module.name] = v.module
    return out


def _kernels_in(value, found, depth=0):
    from bake import runtime

    wp = runtime.warp()
    if isinstance(value, wp.Kernel):
        found.append(value)
    elif depth < 4 and isinstance(value, (list, tuple)):
        for v in value:
            _kernels_in(v, found, depth + 1)
    elif depth < 4 and isinstance(value, dict):
        for v in value.values():
            _kernels_in(v, found, depth + 1)
    return found


# The same for the tables that depend on shapes only (bake/resample): a request reports the keys
# of the resampling plans it used, and the parent reads those plans -- and the destination's texel
# solid angles and the chain's level weights of the same shapes -- from the disk cache into its
# in-memory caches (bake.resample.preload: read-only arrays mapped from the cache's files, at
# most PLAN_CACHE_BYTES of plans), so that later requests find them in memory as a worker's
# later requests do. Only tables already on disk are read; the parent builds none.
PLAN_KEYS = 64  # at most this many plan keys per report (the most recently used)


def _plan_keys():
    """The keys of the plans this process holds that are kept on disk (large enough), most
    recently used last."""
    from bake import layouts
    from bake import resample
    from bake.resample import store

    out = []
    for k in list(resample._plans):
        try:
            lay = layouts.get(k[4])
            fh, fw = lay.face_shape(k[5])
        except Exception:  # noqa: BLE001 - a key the parent could not use anyway
            continue
        if lay.faces * fh * fw >= store.MIN_TEXELS and _simple(list(k)):
            out.append(list(k))
    return out[-PLAN_KEYS:]


def plan_key(k):
    """A reported plan key -> the tuple bake.resample.plan_key makes, or None when it is not one
    (wrong length or types, an unknown layout)."""
    from bake import layouts

    types = (str, int, int, int, str, int, float, int, int)
    if not (isinstance(k, list) and len(k) == len(types)):
        return None
    out = []
    for v, t in zip(k, types):
        if t is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if type(v) is not t:
            return None
        out.append(v)
    if out[0] not in layouts.names() or out[4] not in layouts.names():
        return None
    return tuple(out)


def report():
    """What this request's process built: -> bytes for the parent (JSON, at most REPORT_BYTES)."""
    loaded = sorted(name for name, m in _global_kernels().items() if m.execs)
    calls, seen = [], set()
    for c in _made:
        key = json.dumps(c, sort_keys=True)
        if key not in seen:
            seen.add(key)
            calls.append(c)
    try:
        plans = _plan_keys()
    except Exception:  # noqa: BLE001 - the report only warms the server
        plans = []
    data = json.dumps({"calls": calls, "loaded": loaded, "plans": plans}).encode()
    if len(data) > REPORT_BYTES:
        data = json.dumps({"calls": [], "loaded": loaded, "plans": plans}).encode()
    return data if len(data) <= REPORT_BYTES else json.dumps({"calls": [], "loaded": loaded}).encode()[:REPORT_BYTES]


def warm_steps(doc, done):
    """In the parent: make the factory calls, load the modules and read the plans of a report
    not warmed before, one at a time: a generator that yields (kind, amount) after each unit of
    work ("call", 0), ("module", 1), ("plan", bytes), so that the parent does one unit between
    two looks at its sockets. `done`: the calls, modules and plans already warmed."""
    from bake import runtime

    wp = runtime.warp()
    modules = []
    for c in doc.get("calls", []):
        key = json.dumps(c, sort_keys=True)
        if key in done or not (isinstance(c, list) and len(c) == 4):
            continue
        done.add(key)
        mod = sys.modules.get(str(c[0]))
        f = getattr(getattr(mod, str(c[1]), None), "_bake_factory", None)
        if f is None:
            continue
        modules += [k.module for k in _kernels_in(f(*c[2], **c[3]), [])]
        yield "call", 0
    names = _global_kernels()
    for n in doc.get("loaded", []):
        if n in names and ("module:" + n) not in done:
            done.add("module:" + n)
            modules.append(names[n])
    for m in {id(m): m for m in modules}.values():
        if not m.execs:
            wp.load_module(m, device="cpu")
            yield "module", 1
    for k in doc.get("plans", []):
        key = plan_key(k)
        if key is None or ("plan:" + repr(key)) in done:
            continue
        done.add("plan:" + repr(key))
        from bake import resample

        yield "plan", resample.preload(key)


def warm(doc, done):
    """warm_steps all at once; -> how many kernel modules it loaded."""
    return sum(n for kind, n in warm_steps(doc, done) if kind == "module")


# Read during the start-up but not kept in any state a command's result depends on: PATH (the
# `uname -p` that platform.processor() runs and caches), LANGUAGE (gettext reads it again at
# each call). The request's process has the client's values of both.
NOT_KEPT = ("PATH", "LANGUAGE")


def fingerprint_keys(read, env):
    return sorted((set(read) - set(NOT_KEPT)) | {k for k in env if k.startswith(NATIVE_ENV)})


# ------------------------------------------------------------------------------ the server
class Server:
    def __init__(self, folder, idle_timeout, code, env_keys, env0=None, env_set=None):
        self.folder, self.idle_timeout, self.code = folder, idle_timeout, code
        self.env_keys = env_keys
        env0 = dict(os.environ) if env0 is None else env0
        self.env = {k: env0.get(k) for k in env_keys}
        self.env_set = env_set or {}
        self.started = time.time()
        self.requests = self.refused = 0
        self.children = {}  # pid -> {"conn", "pidfd", "started"}
        self.stopping = None
        self.warmed, self.warmed_modules = set(), 0
        self.warmed_plans = self.warmed_plan_bytes = 0
        self.pending = []  # warm-up work (warm_steps generators) left for idle moments
        self.last_active = time.monotonic()
        self.sel = selectors.DefaultSelector()
        self.own_fds = set()
        self.listener = None

    # -- set-up
    def listen(self):
        path = os.path.join(self.folder, proto.SOCKET)
        try:
            os.unlink(path)  # a stale socket (we hold the lock: no other server is using it)
        except FileNotFoundError:
            pass
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            s.bind(path)
        finally:
            os.umask(old)
        st = os.stat(path)
        self.socket_id = (st.st_dev, st.st_ino)  # remove it at the end only if it is still ours
        s.listen(64)
        s.setblocking(False)
        self.listener = s
        self._own(s.fileno())
        self.sel.register(s, selectors.EVENT_READ, ("accept", None))

    def _own(self, fd):
        os.set_inheritable(fd, False)
        self.own_fds.add(fd)

    def _disown(self, fd):
        self.own_fds.discard(fd)

    # -- the loop
    def run(self):
        self._own(self.sel.fileno())
        signal.signal(signal.SIGTERM, self._on_term)
        signal.signal(signal.SIGINT, self._on_term)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        while True:
            if self.stopping is not None and not self.children:
                break
            if self.pending and not self.children and self.stopping is None:
                # warm-up only when idle: no request running and none waiting (select(0));
                # one unit of work (a module load, a plan read: milliseconds) at a time
                try:
                    events = self.sel.select(0)
                except InterruptedError:
                    continue
                if not events:
                    self._warm_step()
                    continue
                self._handle(events)
                continue
            timeout = 1.0  # a signal handled during select() (SIGTERM: stop) is seen within this
            if self.idle_timeout and not self.children and self.stopping is None:
                timeout = min(timeout, max(0.0, self.last_active + self.idle_timeout - time.monotonic()))
                if timeout == 0.0:
                    self.stop(f"idle for {self.idle_timeout:g} s")
                    continue
            try:
                events = self.sel.select(timeout)
            except InterruptedError:
                continue
            self._handle(events)
        self._close_listener()
        log(f"stopped: {self.stopping}")

    def _handle(self, events):
        for key, _ in events:
            what, data = key.data
            if what == "accept":
                self._accept()
            elif what == "child":
                self._reap(data)
            elif what == "conn":
                self._from_client(data, key.fileobj)

    def _on_term(self, signum, frame):
        self.stop(f"signal {signal.Signals(signum).name}")

    def stop(self, why):
        if self.stopping is None:
            self.stopping = why
            self._close_listener()

    def _close_listener(self):
        if self.listener is None:
            return
        try:
            self.sel.unregister(self.listener)
        except (KeyError, ValueError):
            pass
        path = os.path.join(self.folder, proto.SOCKET)
        try:
            st = os.stat(path)
            if (st.st_dev, st.st_ino) == self.socket_id:
                os.unlink(path)
        except OSError:
            pass
        self._disown(self.listener.fileno())
        self.listener.close()
        self.listener = None

    # -- requests
    def _accept(self):
        try:
            conn, _ = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        self._own(conn.fileno())
        fds = []
        try:
            conn.setblocking(True)
            conn.settimeout(HANDSHAKE_SECONDS)
            pid, uid, _ = proto.peer_uid(conn)
            if uid != os.getuid():
                self._refuse(conn, f"uid {uid} is not the server's")
                return
            doc, fds = self._recv_request(conn)
            if doc is None:
                self._close(conn)
                return
            op = doc.get("op")
            if op == "status":
                proto.send_frame(conn, self.status())
                self._close(conn)
            elif op == "stop":
                proto.send_frame(conn, {"ok": True, "pid": os.getpid(), "running": len(self.children)})
                self._close(conn)
                self.stop("bake server stop")
            elif op == "run":
                why = self.refusal(doc, fds)
                if why:
                    self.refused += 1
                    self._refuse(conn, why)
                    if why.startswith("the code changed"):
                        self.stop(why)
                    return
                self._fork(conn, doc, fds)
                fds = []
            else:
                self._refuse(conn, f"unknown op {op!r}")
        except (OSError, ValueError) as exc:
            log(f"request failed: {exc}")
            self._close(conn)
        finally:
            for fd in fds:
                os.close(fd)

    def _recv_request(self, conn):
        head, fds, _, _ = socket.recv_fds(conn, 4, 8)
        if len(head) < 4:
            head += proto._recv_exact(conn, 4 - len(head)) or b""
            if len(head) < 4:
                return None, fds
        n = int.from_bytes(head, "big")
        if n > proto.MAX_FRAME:
            raise ValueError(f"a request of {n} bytes")
        body = proto._recv_exact(conn, n)
        if body is None:
            return None, fds
        return json.loads(body.decode("utf-8")), fds

    def refusal(self, doc, fds):
        """Why this server must not run the request (the client then runs it), or None."""
        if doc.get("v") != proto.PROTOCOL:
            return f"protocol {doc.get('v')!r} (server speaks {proto.PROTOCOL})"
        if len(fds) != 4:
            return f"{len(fds)} file descriptors (expected stdin, stdout, stderr and the working folder)"
        mine = {"exe": os.path.realpath(sys.executable), "prefix": sys.prefix, "package": proto.package_dir()}
        theirs = {"exe": os.path.realpath(str(doc.get("exe"))), "prefix": doc.get("prefix"), "package": doc.get("package")}
        for name in mine:
            if theirs[name] != mine[name]:
                return f"the client's {name} {theirs[name]!r} is not the server's {mine[name]!r}"
        env = doc.get("env")
        if not isinstance(env, dict) or not isinstance(doc.get("argv"), list):
            return "a malformed request"
        for k in self.env_keys:
            if env.get(k) != self.env[k]:
                return f"${k} differs from the server's (it was read when the server started)"
        for k in env:
            if k.startswith(NATIVE_ENV) and k not in self.env:
                return f"${k} is set for the client, not for the server (native libraries read it at load)"
        path = changed(self.code)
        if path is not None:
            return f"the code changed since the server started ({path})"
        return None

    def _refuse(self, conn, why):
        try:
            proto.send_frame(conn, {"ok": False, "why": why})
        except OSError:
            pass
        self._close(conn)

    def _close(self, conn):
        try:
            self.sel.unregister(conn)
        except (KeyError, ValueError):
            pass
        self._disown(conn.fileno())
        conn.close()

    def _fork(self, conn, doc, fds):
        sys.stdout.flush()
        sys.stderr.flush()
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            try:
                code = _child(self, conn, doc, fds, w)
            except BaseException as exc:  # noqa: BLE001 - never return into the server's loop
                try:
                    os.write(2, f"error: bake server: internal error: {type(exc).__name__}: {exc} (a bug in bake "
                                "server)\n".encode())
                except OSError:
                    pass
                code = 70
            os._exit(code)
        for fd in fds:
            os.close(fd)
        os.close(w)
        os.set_blocking(r, False)
        self._own(r)
        self.requests += 1
        self.last_active = time.monotonic()
        conn.setblocking(False)
        pidfd = os.pidfd_open(pid)
        self._own(pidfd)
        self.children[pid] = {"conn": conn, "pidfd": pidfd, "started": time.time(), "gone": False, "report": r}
        self.sel.register(pidfd, selectors.EVENT_READ, ("child", pid))
        self.sel.register(conn, selectors.EVENT_READ, ("conn", pid))

    def _from_client(self, pid, conn):
        """Bytes from a client whose request runs: signals to forward; end of stream: it is gone."""
        child = self.children.get(pid)
        try:
            data = conn.recv(64)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if child is None:
            return
        if not data:
            self.sel.unregister(conn)
            child["gone"] = True
            _signal(pid, signal.SIGTERM)  # the client was killed: cancel its request
            return
        for signum in data:
            if signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                _signal(pid, signum)

    def _reap(self, pid):
        child = self.children.pop(pid)
        try:
            _, status = os.waitpid(pid, 0)
        except ChildProcessError:
            status = 70 << 8
        self.sel.unregister(child["pidfd"])
        self._disown(child["pidfd"])
        os.close(child["pidfd"])
        conn = child["conn"]
        if not child["gone"]:
            try:
                conn.setblocking(True)
                conn.settimeout(1.0)
                proto.send_frame(conn, {"status": status})
            except OSError:
                pass
        self._close(conn)
        self._warm(child["report"])
        self.last_active = time.monotonic()

    def _warm(self, fd):
        """Read the reaped request's report and warm this process with it (see warm())."""
        data = b""
        try:
            while len(data) <= REPORT_BYTES:
                got = os.read(fd, 65536)
                if not got:
                    break
                data += got
        except OSError:
            pass
        finally:
            self._disown(fd)
            os.close(fd)
        if not data or self.stopping is not None:
            return
        try:
            doc = json.loads(data.decode())
        except ValueError as exc:
            log(f"warm-up failed: a report that is not JSON: {exc}")
            return
        if isinstance(doc, dict):  # warmed in the idle moments that follow (run())
            self.pending.append({"steps": warm_steps(doc, self.warmed), "modules": 0, "plans": 0, "bytes": 0,
                                 "seconds": 0.0})

    def _warm_step(self):
        """One unit of the oldest pending warm-up (see warm_steps); a finished one is logged."""
        job = self.pending[0]
        t0 = time.perf_counter()
        try:
            kind, amount = next(job["steps"])
        except StopIteration:
            kind = None
        except Exception as exc:  # noqa: BLE001 - a warm-up that fails leaves the requests to load their own
            log(f"warm-up failed: {type(exc).__name__}: {exc}")
            kind = None
        job["seconds"] += time.perf_counter() - t0
        if kind == "module":
            job["modules"] += 1
            self.warmed_modules += 1
        elif kind == "plan" and amount:
            job["plans"] += 1
            job["bytes"] += amount
            self.warmed_plans += 1
            self.warmed_plan_bytes += amount
        if kind is None:
            self.pending.pop(0)
            if job["modules"] or job["plans"]:
                log(f"warmed {job['modules']} kernel module(s) and {job['plans']} resampling plan(s) "
                    f"({job['bytes'] / 2**20:.1f} MiB) in {job['seconds']:.2f} s")
        import threading

        if threading.active_count() != 1:
            self.stop(f"a thread is running in the server after a warm-up ({threading.enumerate()}): "
                      "forking it is not safe")

    def status(self):
        return {"ok": True, "pid": os.getpid(), "started": self.started, "uptime": time.time() - self.started,
                "requests": self.requests, "refused": self.refused, "running": len(self.children),
                "idle_timeout": self.idle_timeout, "exe": sys.executable, "package": proto.package_dir(),
                "folder": self.folder, "code_changed": changed(self.code),
                "rss_kib": _rss_kib(), "env_keys": self.env_keys,
                "warmed_modules": self.warmed_modules, "warmed_plans": self.warmed_plans,
                "warmed_plan_bytes": self.warmed_plan_bytes, "warm_up_pending": len(self.pending)}


def _signal(pid, signum):
    try:
        os.kill(pid, signum)
    except ProcessLookupError:
        pass


def _rss_kib():
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


# ------------------------------------------------------------------------------ the request's process
def _child(server, conn, doc, fds, report_fd):
    """Become the client's `bake` process and run its command line; -> exit status."""
    import io
    import threading

    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # as the interpreter sets it at start-up
    try:
        signal.set_wakeup_fd(-1)
    except ValueError:
        pass
    keep = conn.fileno()
    for fd in list(server.own_fds):
        if fd not in (keep, report_fd):
            try:
                os.close(fd)
            except OSError:
                pass
    conn.setblocking(True)
    conn.settimeout(None)
    stdin, stdout, stderr, cwd = fds
    for src, dst in ((stdin, 0), (stdout, 1), (stderr, 2)):
        os.dup2(src, dst)
    os.fchdir(cwd)
    for fd in fds:
        if fd > 2:
            os.close(fd)
    os.environ.clear()
    os.environ.update({str(k): str(v) for k, v in doc["env"].items()})
    for k, v in server.env_set.items():
        os.environ.setdefault(k, v)
    time.tzset()
    os.umask(int(doc.get("umask", 0o022)))
    _limits(doc.get("rlimits") or {})
    streams = []
    for fd, conf, mode in ((0, doc["stdio"][0], "r"), (1, doc["stdio"][1], "w"), (2, doc["stdio"][2], "w")):
        streams.append(_text_stream(io, fd, mode, conf))
    sys.stdin, sys.stdout, sys.stderr = streams
    sys.__stdin__, sys.__stdout__, sys.__stderr__ = streams
    argv = [str(a) for a in doc["argv"]]
    sys.argv = argv
    proto.send_frame(conn, {"pid": os.getpid()})
    from bake import cli

    code = 0
    try:
        cli.main(argv[1:])
    except SystemExit as exc:
        code = exc.code
    if code is None:
        code = 0
    elif not isinstance(code, int):  # sys.exit("text"): printed, status 1 (as the interpreter does)
        print(code, file=sys.stderr)
        code = 1
    for t in threading.enumerate():  # the interpreter's exit waits for non-daemon threads
        if t is not threading.main_thread() and not t.daemon:
            t.join()
    import logging

    logging.shutdown()
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except (OSError, ValueError):
            pass
    try:
        proto.send_frame(conn, {"exit": code})
    except OSError:
        pass
    try:
        os.write(report_fd, report())
    except Exception:  # noqa: BLE001 - the report only warms the server; the request is done
        pass
    return code & 0xFF


def _text_stream(io, fd, mode, conf):
    if conf is None:
        return None
    encoding, errors, line_buffering, write_through = conf
    if mode == "r":
        raw = io.FileIO(fd, "r", closefd=False)
        return io.TextIOWrapper(io.BufferedReader(raw), encoding=encoding, errors=errors, line_buffering=line_buffering)
    raw = io.FileIO(fd, "w", closefd=False)
    buf = raw if write_through else io.BufferedWriter(raw)
    return io.TextIOWrapper(buf, encoding=encoding, errors=errors, line_buffering=line_buffering,
                            write_through=write_through)


def _limits(limits):
    try:
        import resource
    except ImportError:
        return
    for name, (soft, hard) in limits.items():
        which = getattr(resource, name, None)
        if which is None:
            continue
        try:
            cur_soft, cur_hard = resource.getrlimit(which)
            new_hard = hard if cur_hard == resource.RLIM_INFINITY or (hard != resource.RLIM_INFINITY
                                                                      and hard <= cur_hard) else cur_hard
            new_soft = soft if new_hard == resource.RLIM_INFINITY or (soft != resource.RLIM_INFINITY
                                                                      and soft <= new_hard) else new_hard
            resource.setrlimit(which, (new_soft, new_hard))
        except (ValueError, OSError):
            pass


# ------------------------------------------------------------------------------ entry
def log(text):
    print(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} bake server[{os.getpid()}]: {text}", file=sys.stderr, flush=True)


def prepare_folder(folder):
    """Create the runtime folder (0700) if needed and check that it is private; -> its path."""
    try:
        os.mkdir(folder, 0o700)
    except FileExistsError:
        pass
    proto.check_private(folder)
    return folder


def take_lock(folder):
    """The folder's lock, held for the server's life: -> its fd, or None when another server has it."""
    fd = os.open(os.path.join(folder, LOCK), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return None
        raise
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def serve(folder, idle_timeout, ready_fd=None):
    """Run the server in this process until it stops; -> exit status. `ready_fd`: a pipe to write
    one line to once the socket listens (or the reason it could not start)."""

    def ready(text):
        if ready_fd is not None:
            try:
                os.write(ready_fd, (text + "\n").encode())
                os.close(ready_fd)
            except OSError:
                pass

    try:
        prepare_folder(folder)
        lock = take_lock(folder)
    except (OSError, proto.Unsafe) as exc:
        ready(f"error: {exc}")
        return 1
    if lock is None:
        ready("running")
        return 0
    code = snapshot()  # before anything of bake beyond this module is imported
    t0 = time.perf_counter()
    env0 = dict(os.environ)
    read = preload()
    keys = fingerprint_keys(read, env0)
    # what the imports set in the environment (OpenImageIO sets OpenImageIO_ROOT): a process's
    # own imports would set it too, so a request's process gets it on top of the client's
    env_set = {k: v for k, v in os.environ.items() if env0.get(k) != v}
    server = Server(folder, idle_timeout, code, keys, env0, env_set)
    server._own(lock)
    try:
        server.listen()
    except OSError as exc:
        ready(f"error: {os.path.join(folder, proto.SOCKET)}: {exc.strerror or exc}")
        return 1
    log(f"listening on {os.path.join(folder, proto.SOCKET)} (pid {os.getpid()}, start-up {time.perf_counter() - t0:.2f} s, "
        f"idle timeout {idle_timeout:g} s; environment checked: {', '.join(keys) or 'none'})")
    # the handlers before "ok": a SIGTERM right after `bake server start` returns must still
    # remove the socket (it killed the process with the socket left behind, seen under load)
    signal.signal(signal.SIGTERM, server._on_term)
    signal.signal(signal.SIGINT, server._on_term)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    ready(f"ok {os.getpid()}")
    try:
        server.run()
    finally:
        server._close_listener()
    return 0


ENTRY = "import sys; from bake.cli.server import main; sys.exit(main(sys.argv[1:]))"


def command_line(folder, idle_timeout, ready_fd=None):
    """The argv of a fresh server process (what `bake server start` runs)."""
    return [sys.executable, "-P", "-c", ENTRY, folder, repr(float(idle_timeout)), "-" if ready_fd is None else str(ready_fd)]


def main(args):
    folder, idle, ready = args
    return serve(folder, float(idle), None if ready == "-" else int(ready))
