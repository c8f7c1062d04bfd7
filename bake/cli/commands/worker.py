"""bake worker: a persistent worker for build systems (Bazel's JSON worker protocol).

A content build calls a baker once per asset; as processes, each call pays Python's start-up,
`import warp` and the kernel loads again (0.5-0.7 s here). `bake worker --persistent_worker`
stays up and runs one command line per request in the same process, so warp, its loaded kernels
and the in-memory plan and product caches are paid for once.

Protocol (Bazel's JSON worker protocol, https://bazel.build/remote/creating): stdin carries one
WorkRequest JSON object per line,

    {"arguments": ["convert", "in.hdr", "out.exr", "--size", "512"],
     "inputs": [{"path": "in.hdr", "digest": "..."}], "requestId": 0}

and stdout one WorkResponse per line, in the order the requests came,

    {"exitCode": 0, "output": "<the command's stdout, then its stderr>", "requestId": 0}

- `arguments` are what follows `bake` on a command line; a request runs exactly as that command
  line does (the same click tree through `bake.cli.main`: the same gates, the same error lines
  and exit statuses, the same output bytes). Field names are read in camelCase (the JSON mapping)
  or snake_case (the proto's); unknown fields are ignored, as proto3 JSON parsers do.
- `inputs` are checked for shape and otherwise unused: bake's caches key by content themselves.
- `requestId` != 0 (multiplex) is answered with the same id; requests are run one at a time in
  the order they arrive, so responses come in request order. A `cancel` request is ignored (its
  request has already been answered). `sandboxDir` (multiplex sandboxing) is the request's
  working folder.
- A failing request answers with its exit status and its `error:` line and the worker stays up;
  so does a line that is not a WorkRequest (exit status 2, `error: worker: line N: ...`, the
  requestId 0 when it cannot be read). End of stdin ends the worker (status 0). SIGTERM / SIGHUP
  / Ctrl-C during a request answer it (status 143 / 129 / 130) and end the worker.
- Nothing a command prints can corrupt the stream: responses go to a private duplicate of the
  original stdout; file descriptor 1 then points at stderr (native libraries' prints land in the
  worker's log) and sys.stdout / sys.stderr are captured per request. stdin is /dev/null for
  the commands.

Without --persistent_worker (Bazel runs the tool that way when workers are off) the arguments,
with `@FILE` read as one argument per line, are run once as a command line and the worker exits
with its status, as the protocol asks of a worker.
"""

import contextlib
import io
import json
import os
import sys

import click

MALFORMED = 2  # exit status of a line that is not a WorkRequest (a usage error, as click's)
TERMINATED = (129, 130, 143)  # SIGHUP, Ctrl-C, SIGTERM during a request: answer it, then stop

_serving = False  # a request may not start another worker inside this one
# One stdout and one stderr buffer for every request: click caches a wrapper per stream object it
# has seen (click._compat's WeakKeyDictionary, whose value holds its key), so a new StringIO per
# request would never be freed (measured: +14 MiB over 1000 `bake schema` requests).
_captured = (io.StringIO(), io.StringIO())
# glibc's malloc raises its mmap threshold as large blocks are freed, so a long-lived process keeps
# the images of earlier requests in its heap; a fixed 1 MiB threshold hands every image-sized block
# back to the system when it is freed (measured with the same setting through MALLOC_MMAP_THRESHOLD_=1048576:
# a 2k -> 512 convert request peaked at 345 MiB RSS instead of 373, at the same CPU). M_MMAP_THRESHOLD is -3 in glibc's malloc.h.
M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES = -3, 1 << 20


class Malformed(Exception):
    def __init__(self, what, request_id=0):
        super().__init__(what)
        self.request_id = request_id


def _field(req, camel, snake, default):
    return req[camel] if camel in req else req.get(snake, default)


def parse_request(raw, line):
    """One stdin line -> (request_id, arguments, sandbox_dir, cancel); Malformed names what is wrong."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise Malformed(f"line {line}: not UTF-8 text (expected one WorkRequest JSON object per line)") from None
    try:
        req = json.loads(text)
    except ValueError as exc:
        raise Malformed(f"line {line}: not JSON: {exc} (expected one WorkRequest JSON object per line)") from None
    if not isinstance(req, dict):
        raise Malformed(f"line {line}: a JSON {type(req).__name__} (expected a WorkRequest object)")
    rid = _field(req, "requestId", "request_id", 0)
    if isinstance(rid, str) and rid.lstrip("-").isdigit():  # the JSON mapping may quote integers
        rid = int(rid)
    if isinstance(rid, bool) or not isinstance(rid, int):
        raise Malformed(f"line {line}: requestId {rid!r} (expected an integer)")
    args = _field(req, "arguments", "arguments", [])
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
        raise Malformed(f"line {line}: arguments {args!r} (expected a list of strings)", rid)
    inputs = _field(req, "inputs", "inputs", [])
    if not isinstance(inputs, list) or not all(
            isinstance(i, dict) and isinstance(i.get("path", ""), str) and isinstance(i.get("digest", ""), str)
            for i in inputs):
        raise Malformed(f"line {line}: inputs (expected a list of {{\"path\": string, \"digest\": string}})", rid)
    sandbox = _field(req, "sandboxDir", "sandbox_dir", "") or None
    if sandbox is not None and not isinstance(sandbox, str):
        raise Malformed(f"line {line}: sandboxDir {sandbox!r} (expected a folder path)", rid)
    return rid, args, sandbox, bool(req.get("cancel", False))


def run_request(argv, sandbox=None):
    """Run `bake ARGV` in this process as a fresh process would: -> (exit status, stdout + stderr)."""
    from bake import cli, fileio

    out, err = _captured
    for buf in _captured:
        buf.seek(0)
        buf.truncate()
    here = os.getcwd()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), open(os.devnull) as nothing:
        saved_stdin, sys.stdin = sys.stdin, nothing
        try:
            if sandbox is not None:
                os.chdir(sandbox)
            cli.main(list(argv))
        except SystemExit as exc:
            code = exc.code
        except BaseException as exc:  # noqa: BLE001 - bake.cli.main handles everything; a bug must not end the worker
            code = 70
            print(f"error: internal error: {type(exc).__name__}: {exc} (a bug in bake worker)", file=err)
        finally:
            sys.stdin = saved_stdin
            os.chdir(here)
            # The worker command's own guard (bake.cli) is still open, so leaving the request's
            # guard does not forget the inputs it read: forget them here, as a fresh process's
            # exit would (otherwise a later request could not write over an earlier one's input).
            with fileio._lock:
                fileio._protected.clear()
    if code is None:
        code = 0
    elif not isinstance(code, int):  # sys.exit("message"): printed, status 1 (as the interpreter does)
        err.write(f"{code}\n")
        code = 1
    return code, out.getvalue() + err.getvalue()


def response(request_id, code, output):
    return (json.dumps({"exitCode": code, "output": output, "requestId": request_id}, separators=(",", ":"))
            + "\n").encode("ascii")


def _release_freed_images():
    """Fix glibc malloc's mmap threshold (above); a no-op where libc is not glibc."""
    import ctypes
    import ctypes.util

    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    except (OSError, AttributeError):
        pass


def serve(requests, responses):
    """Answer every line of the binary stream `requests` on `responses` until end of input;
    -> the worker's exit status."""
    line = 0
    for raw in iter(requests.readline, b""):
        line += 1
        if not raw.strip():
            continue
        try:
            rid, args, sandbox, cancel = parse_request(raw, line)
        except Malformed as exc:
            responses.write(response(exc.request_id, MALFORMED, f"error: worker: {exc}\n"))
            responses.flush()
            continue
        if cancel:  # requests run in order, so the one it names has been answered already
            continue
        code, output = run_request(args, sandbox)
        responses.write(response(rid, code, output))
        responses.flush()
        if code in TERMINATED:
            return code
    return 0


@contextlib.contextmanager
def _protocol_streams():
    """(requests, responses): private duplicates of fd 0 and fd 1; fd 1 then points at stderr and
    fd 0 at /dev/null, so nothing else in the process reads the requests or writes into the
    responses (Python or native code)."""
    sys.stdout.flush()
    rfd, wfd = os.dup(0), os.dup(1)
    os.dup2(2, 1)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    with os.fdopen(rfd, "rb", buffering=0) as requests, os.fdopen(wfd, "wb", buffering=0) as responses:
        yield requests, responses


def _expand(args):
    """Bazel's fallback when workers are off: `@FILE` is one argument per line."""
    out = []
    for a in args:
        if a.startswith("@") and len(a) > 1:
            try:
                with open(a[1:], encoding="utf-8") as f:
                    out += f.read().splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                from bake.errors import BakeError

                raise BakeError(a[1:], f"cannot read the argument file: {exc} (expected a UTF-8 file, one argument "
                                       "per line)") from None
        else:
            out.append(a)
    return out


@click.command(name="worker", context_settings={"ignore_unknown_options": True})
@click.option("--persistent_worker", "--persistent-worker", "persistent", is_flag=True,
              help="Serve WorkRequests on stdin (Bazel passes this flag when it starts a worker).")
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(persistent, args):
    """Serve bake commands to a build system over Bazel's JSON worker protocol (one WorkRequest
    per line on stdin, one WorkResponse per line on stdout), in one long-lived process.

    Without --persistent_worker, ARGS (an @FILE holds one argument per line) run once as a
    command line. See docs/worker.md.
    """
    global _serving
    if _serving:
        raise click.UsageError("a worker cannot be started by a worker request (expected another bake command)")
    if not persistent:
        argv = _expand(args)
        if not argv:
            raise click.UsageError("nothing to run (expected --persistent_worker, or a command line / @FILE)")
        from bake import cli

        cli.main(argv)  # one-shot: exactly `bake ARGV` (raises SystemExit with its status)
    from bake import runtime

    _release_freed_images()
    runtime.preload()  # warp's import overlaps the wait for the first request
    _serving = True
    try:
        with _protocol_streams() as (requests, responses):
            code = serve(requests, responses)
    finally:
        _serving = False
    sys.exit(code)
