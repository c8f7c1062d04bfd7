"""bake server start|stop|status: a warm process that runs `bake ...` command lines for the thin
client (bake/client.py), so a build system that calls bake once per asset does not pay Python's
start-up, `import warp` and the kernel loads in every call. See docs/server.md."""

import json
import os
import sys
import time

import click

START_SECONDS = 180.0  # how long `start` waits for the server's socket (imports + warp on a loaded machine)
STOP_SECONDS = 60.0  # how long `stop` waits for the server to end (its running requests finish first)
NOT_RUNNING = 3  # `status` exit status when no server runs (as LSB init scripts: "program is not running")


def _ask(op, folder):
    """{"ok": ...} of a status / stop request to the running server, or None when none answers."""
    from bake import client

    try:
        sock = client.connect(folder, timeout=10.0)
    except client.Unsafe as exc:
        from bake.errors import BakeError

        raise BakeError(str(exc)) from None
    if sock is None:
        return None
    with sock:
        client.send_frame(sock, {"v": client.PROTOCOL, "op": op})
        return client.recv_frame(sock)


def _last_log_line(folder):
    from bake.cli.server import LOG

    try:
        with open(os.path.join(folder, LOG), encoding="utf-8", errors="replace") as f:
            lines = [ln.strip() for ln in f if ln.strip()]
    except OSError:
        return None
    return lines[-1] if lines else None


def _start(folder, idle_timeout, foreground):
    import subprocess

    from bake.cli import server
    from bake.errors import BakeError

    try:
        server.prepare_folder(folder)
    except server.proto.Unsafe as exc:
        raise BakeError(str(exc)) from None
    except OSError as exc:
        raise BakeError(folder, f"cannot create the server folder: {exc.strerror or exc} (expected a writable "
                                "private folder; set BAKE_SERVER_DIR)") from None
    running = _ask("status", folder)
    if running is not None:
        click.echo(f"bake server: already running (pid {running['pid']}, socket "
                   f"{os.path.join(folder, server.proto.SOCKET)})")
        return
    if foreground:
        sys.stdout.flush()
        sys.stderr.flush()
        os.execv(sys.executable, server.command_line(folder, idle_timeout))
    r, w = os.pipe()
    with open(os.open(os.path.join(folder, server.LOG), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as logf:
        proc = subprocess.Popen(server.command_line(folder, idle_timeout, w), stdin=subprocess.DEVNULL,
                                stdout=logf, stderr=logf, pass_fds=(w,), start_new_session=True, close_fds=True)
    os.close(w)
    t0 = time.perf_counter()
    got = b""
    with os.fdopen(r, "rb") as ready:
        import select

        while time.perf_counter() - t0 < START_SECONDS:
            if select.select([ready], [], [], 0.5)[0]:
                got = ready.readline()
                break
            if proc.poll() is not None:
                break
    line = got.decode("utf-8", "replace").strip()
    if line.startswith("ok "):
        click.echo(f"bake server: started (pid {line.split()[1]}, socket {os.path.join(folder, server.proto.SOCKET)}, "
                   f"start-up {time.perf_counter() - t0:.1f} s, idle timeout {idle_timeout:g} s)")
        return
    if line == "running":
        click.echo("bake server: already running")
        return
    if proc.poll() is None:
        proc.kill()
    why = line[len("error: "):] if line.startswith("error: ") else (_last_log_line(folder) or "no answer")
    raise BakeError(folder, f"the server did not start: {why} (expected it to listen within {START_SECONDS:g} s; "
                            f"see {os.path.join(folder, server.LOG)})")


def _stop(folder):
    got = _ask("stop", folder)
    if got is None:
        click.echo("bake server: not running")
        return
    pid = got["pid"]
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < STOP_SECONDS:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.02)
    else:
        from bake.errors import BakeError

        raise BakeError(f"the server (pid {pid}) did not end within {STOP_SECONDS:g} s (expected its running "
                        "requests to finish)")
    click.echo(f"bake server: stopped (pid {pid})")


def _status(folder, as_json):
    from bake import client

    got = _ask("status", folder)
    if as_json:
        click.echo(json.dumps(got if got is not None else {"ok": False, "folder": folder}, indent=2))
    elif got is None:
        last = _last_log_line(folder)
        click.echo(f"bake server: not running (folder {folder})" + (f"; last log line: {last}" if last else ""))
    else:
        rss = got.get("rss_kib")
        click.echo(f"bake server: running (pid {got['pid']}, up {got['uptime']:.0f} s, {got['requests']} request(s) "
                   f"served, {got['refused']} refused, {got['running']} running, "
                   f"RSS {'-' if rss is None else f'{rss / 1024:.0f} MiB'}, idle timeout {got['idle_timeout']:g} s)")
        click.echo(f"  socket {os.path.join(folder, client.SOCKET)}")
        click.echo(f"  python {got['exe']}; bake {got['package']}")
        if got.get("code_changed"):
            click.echo(f"  the code changed since it started ({got['code_changed']}): the next request stops it")
    if got is None:
        sys.exit(NOT_RUNNING)


@click.command(name="server")
@click.argument("action", type=click.Choice(["start", "stop", "status"]))
@click.option("--idle-timeout", type=click.FloatRange(min=0), default=900.0, show_default=True, metavar="SECONDS",
              help="start: end the server after this long without a request (0: never).")
@click.option("--foreground", is_flag=True, help="start: run the server in this process (logs on stderr) "
                                                  "instead of in the background.")
@click.option("--json", "as_json", is_flag=True, help="status: print machine-readable JSON.")
def command(action, idle_timeout, foreground, as_json):
    """Start, stop or query the bake server: a warm process (warp and the kernels loaded) that
    runs `bake ...` command lines for the `bake` script, one forked process per request.

    Started explicitly only. While it runs, `bake CMD ...` is sent to it when the interpreter,
    venv, code and start-up environment match (else it runs in-process as usual); outputs, error
    lines and exit statuses are those of the process. BAKE_SERVER=off never uses it. The socket
    lives in $BAKE_SERVER_DIR (default $XDG_RUNTIME_DIR/bake, else /tmp/bake-<uid>), mode 0700.
    `status` exits with 3 when no server runs. See docs/server.md.
    """
    from bake import client

    folder = client.runtime_dir()
    if action == "start":
        _start(folder, idle_timeout, foreground)
    elif action == "stop":
        _stop(folder)
    else:
        _status(folder, as_json)
