"""The `bake` command line: arguments -> settings -> pipeline -> files.

Each sub-command lives in its own module under `bake/cli/commands/` and exposes a click command
named `command`; they are discovered here, so adding a product never edits this file. One
handler turns the project's own errors into a single `error: ...` line and exit status 1.
"""

import importlib
import logging
import os
import pkgutil
import sys
import threading

import click

from bake import __version__
from bake.cli import commands
from bake.errors import BakeError


class _Group(click.Group):
    def list_commands(self, ctx):
        return sorted(_discover())

    def get_command(self, ctx, name):
        mods = _discover()
        if name not in mods:
            return None
        cmd = importlib.import_module(f"bake.cli.commands.{mods[name]}").command
        if not getattr(cmd, "_bake_gated", False):
            cmd.callback = _gated(cmd, cmd.callback)
            cmd._bake_gated = True
        return cmd

    def format_commands(self, ctx, formatter):
        """`bake --help`'s command list, from each module's source (ast) instead of importing it:
        a command module pulls in numpy, OpenImageIO and the products (1-1.5 s for all of them)
        when only their one-line help is shown. A module whose help cannot be read that way is
        imported, as click would."""
        rows = []
        mods = _discover()  # one scan of bake/cli/commands (list_commands is sorted(_discover()))
        limit = formatter.width - 6 - max((len(n) for n in mods), default=0)
        for name in sorted(mods):
            found = _static_help(mods[name])
            if found is None:
                cmd = self.get_command(ctx, name)
                if cmd is None or cmd.hidden:
                    continue
                rows.append((name, cmd.get_short_help_str(limit)))
            elif not found["hidden"]:
                # a bare Command with the same texts shortens them exactly as the real one would
                stand_in = click.Command(name, help=found["help"], short_help=found["short_help"])
                rows.append((name, stand_in.get_short_help_str(limit)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _static_help(module):
    """{"help", "short_help", "hidden"} of `command` in bake/cli/commands/<module>.py, read from its
    source: the docstring (cleaned as click cleans it) and the click.command(...) keywords, or
    None when they are not plain literals (then the module is imported)."""
    import ast
    from pathlib import Path

    try:
        tree = ast.parse(Path(commands.__path__[0], f"{module}.py").read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError):
        return None
    for node in tree.body:
        if not (isinstance(node, ast.FunctionDef) and node.name == "command"):
            continue
        for dec in node.decorator_list:
            if isinstance(dec, ast.Call) and ast.unparse(dec.func) in ("click.command", "command"):
                kw = {}
                for k in dec.keywords:
                    if k.arg in ("help", "short_help", "hidden"):
                        if not isinstance(k.value, ast.Constant):
                            return None
                        kw[k.arg] = k.value.value
                text = kw.get("help", ast.get_docstring(node, clean=False))
                if text is None:
                    return None
                return {"help": text, "short_help": kw.get("short_help"), "hidden": bool(kw.get("hidden", False))}
        return None
    return None


def _gated(cmd, callback):
    """Run the output gate across a command's arguments before the command itself: every value of
    an OutputPath parameter against every value of an InputSpec parameter and against each other
    (bake.gates.outputs.check). The per-value checks already ran when click converted them."""
    import functools

    from bake.cli.commands._common import InputSpec, OutputPath

    ins = [p.name for p in cmd.params if isinstance(p.type, InputSpec)]
    outs = [p.name for p in cmd.params if isinstance(p.type, OutputPath)]

    @functools.wraps(callback)
    def run(*args, **kwargs):
        import math

        for p in cmd.params:  # click's FloatRange lets NaN through (every comparison with it is false)
            v = kwargs.get(p.name)
            for x in (v if isinstance(v, (list, tuple)) else [v]):
                if isinstance(x, float) and not math.isfinite(x):
                    raise click.BadParameter(f"{x} is not a finite number (expected a finite number)", param=p)
        if outs:
            from bake.gates import outputs

            def values(names):
                got = []
                for n in names:
                    v = kwargs.get(n)
                    got += [str(x) for x in (v if isinstance(v, (list, tuple)) else [v]) if x is not None]
                return got

            outputs.check(values(outs), values(ins))
        return callback(*args, **kwargs)

    return run


def _discover():
    """Command name -> module name, without importing the modules (keeps `--help` fast)."""
    found = {}
    for info in pkgutil.iter_modules(commands.__path__):
        if info.name.startswith("_"):
            continue
        found[info.name.replace("_", "-")] = info.name
    return found


def _memory_budget(ctx, param, value):
    if value is not None:
        from bake.gates.budget import ENV, parse_bytes

        try:
            parse_bytes(value)
        except BakeError as exc:  # a bad option value is a usage error (exit status 2)
            raise click.BadParameter(exc.what, ctx=ctx, param=param) from None
        os.environ[ENV] = value  # also read by batch worker processes
    return value


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="bake")
@click.option("--memory-budget", metavar="SIZE", default=None, expose_value=False, callback=_memory_budget,
              help="Refuse work whose memory estimate exceeds SIZE (e.g. 8G; default: half the physical memory, "
                   "or $BAKE_MEMORY_BUDGET).")
def cli():
    """Bake image-based lighting assets: layouts, specular chains, irradiance, BRDF tables.

    Any input may be a file OpenImageIO reads or a built-in procedural environment such as
    `procedural:sky`, `procedural:uniform`, `procedural:direction` or `procedural:axes`.

    Exit status: 0 done; 1 bad input, settings or output (one `error:` line on stderr); 2 a
    usage error (unknown option, bad value); 70 an internal error (a bug: one line, the
    traceback with BAKE_DEBUG=1); 130 interrupted; 143 terminated (SIGTERM).
    """


class _EchoHandler(logging.Handler):
    """Log records as `warning: ...` lines on stderr (lossy fixes, skipped work)."""

    def emit(self, record):
        click.echo(f"{record.levelname.lower()}: {record.getMessage()}", err=True)


def _setup_logging():
    log = logging.getLogger("bake")
    if not any(isinstance(h, _EchoHandler) for h in log.handlers):
        log.addHandler(_EchoHandler(level=logging.INFO))
    log.setLevel(logging.WARNING)


def main(argv=None):
    """The `bake` entry point. With argv given (tests, other Python callers) it ends in
    sys.exit as usual; from the command line (argv None) it flushes and leaves through
    os._exit once its work is done, which spares the interpreter's teardown of warp and its
    loaded kernel modules (0.1-0.3 s of a `bake specular` run) -- unless a non-daemon thread is
    still running, which the normal exit would wait for.

    SIGTERM (CI's `timeout`, `kill`) and SIGHUP unwind the command as Ctrl-C does, so every
    write in progress removes its temporary file (bake.fileio); the exit status is then 128 +
    the signal's number (143 for SIGTERM, 129 for SIGHUP; 130 for Ctrl-C)."""
    previous = _catch_signals()
    try:
        _main(argv)
    except SystemExit as exc:
        code = exc.code
        if _signalled or code == 130:  # interrupted: remove what a write could not (see bake.fileio)
            from bake import fileio

            fileio.remove_live()
            if _signalled and code == 130:
                code = exc.code = 128 + _signalled
        if "bake.resample.store" in sys.modules:  # resampling plans still being written to the cache
            sys.modules["bake.resample.store"].wait()
        if argv is not None or any(t.is_alive() and not t.daemon for t in threading.enumerate()
                                   if t is not threading.main_thread()):
            raise
        if code is not None and not isinstance(code, int):
            print(code, file=sys.stderr)
            code = 1
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe (`bake --help | head`): nothing to flush to
                pass
        os._exit(code or 0)
    finally:
        _restore_signals(previous)


_signalled = 0  # the signal (SIGTERM / SIGHUP) that is unwinding the command, 0 when none


def _on_signal(signum, frame):
    """SIGTERM / SIGHUP -> KeyboardInterrupt in the main thread (reported `error: interrupted`).
    Only the first: a second one while the command unwinds would cut its cleanup short."""
    global _signalled
    if _signalled:
        return
    _signalled = signum
    raise KeyboardInterrupt


def _catch_signals():
    import signal

    if threading.current_thread() is not threading.main_thread():
        return {}  # signal handlers can only be set from the main thread (an embedding caller's problem)
    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None and signal.getsignal(sig) in (signal.SIG_DFL, None):
            previous[sig] = signal.signal(sig, _on_signal)
    return previous


def _restore_signals(previous):
    import signal

    global _signalled
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    _signalled = 0


def _main(argv):
    _setup_logging()
    try:
        from bake.gates.budget import ENV
        from bake.gates.outputs import guard

        budget = os.environ.get(ENV)  # --memory-budget sets it for this command (and its workers) only
        try:
            with guard():  # no write of this command replaces a file it read
                cli.main(args=argv, prog_name="bake", standalone_mode=False)
        finally:
            if budget is None:
                os.environ.pop(ENV, None)
            else:
                os.environ[ENV] = budget
    except BakeError as exc:
        click.echo(f"error: {exc.line()}", err=True)
        sys.exit(1)
    except click.exceptions.Abort:
        click.echo("error: interrupted", err=True)
        sys.exit(130)
    except click.UsageError as exc:
        click.echo(f"error: {_usage_line(exc)}", err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(f"error: {_one_line(exc.format_message())}", err=True)
        sys.exit(exc.exit_code or 1)
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        sys.exit(130)
    except OSError as exc:
        where = getattr(exc, "filename", None)
        what = exc.strerror or str(exc)
        click.echo(f"error: {where}: {what}" if where else f"error: {what}", err=True)
        sys.exit(1)
    except MemoryError:
        click.echo("error: out of memory (expected smaller sizes; --memory-budget refuses such work before it "
                   "starts)", err=True)
        sys.exit(1)
    except Exception as exc:  # a bug: one line, never a traceback (BAKE_DEBUG=1 shows it)
        if os.environ.get("BAKE_DEBUG"):
            raise
        click.echo(f"error: internal error: {type(exc).__name__}: {_one_line(str(exc))} (a bug in bake; "
                   "BAKE_DEBUG=1 shows the traceback)", err=True)
        sys.exit(70)
    sys.exit(0)


def _one_line(text):
    return " ".join(str(text).split())


def _usage_line(exc):
    """A click usage error as one line: `bake convert: <message> (see 'bake convert --help')`."""
    ctx = exc.ctx
    path = ctx.command_path if ctx is not None else "bake"
    return f"{path}: {_one_line(exc.format_message())} (see '{path} --help')"


if __name__ == "__main__":
    main()
