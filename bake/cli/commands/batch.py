"""bake batch: many configs, or one config over a folder of environments, on all local cores
or on a Dask cluster.

    bake batch configs/*.toml --keep-going
    bake batch --envs hdris/ --config configs/default.toml --out out/hdris
    bake batch --envs hdris/ --config configs/default.toml --cluster local:2
    bake batch configs/*.toml --scheduler tcp://HOST:8786 --cache-dir /shared/bake

With --scheduler or --cluster the items' product graphs run node by node as Dask tasks keyed by
their content keys (bake/pipeline/distributed.py, docs/distributed.md); the outputs, the table and
the report are the same as a local batch's.

Each item is one `bake run` (bake/pipeline/scheduler.py) in a worker process sharing the product cache; the
kernels of each worker get cores / jobs threads. A summary table goes to stdout, a JSON report to
--report (default <out>/batch-report.json), both counting items ok / failed / not run; the exit
status is 1 and the failures are listed when any item failed. Without --keep-going the first
failure stops the items not yet started: they are reported `not run`, which is not a failure.

Refused before any work: two items writing one folder (the same, or one inside the other; two
--envs files with one stem), a report inside an item's folder or over an input. Hidden files
(bake's own temporaries among them) are never environments. SIGTERM / Ctrl-C stop the workers
too, each removing what it was writing (see bake/fileio.py).
"""

import json
import os
import signal
import threading
import time
from pathlib import Path

import click

from bake.cli.commands.run import cache_option, log_options
from bake.errors import BakeError

ENV_EXTS = (".exr", ".hdr", ".pfm", ".tif", ".tiff", ".png", ".jpg", ".jpeg")
NOT_RUN = "not run (an earlier item failed; use --keep-going)"

# -------------------------------------------------------------------------- worker processes
# A worker unwinds on SIGTERM / SIGHUP / SIGINT as the `bake` process does (bake/cli/__init__.py), so the
# writes of the item it is running remove their temporaries, then it exits with 128 + the signal;
# an idle worker just exits. A worker whose parent is gone (kill -9 of `bake batch`) stops itself
# the same way instead of running on unseen.
_busy = False
_stopping = 0
PARENT_POLL_SECONDS = 0.5


def _worker_signal(signum, frame):
    global _stopping
    if _stopping:
        return  # already unwinding: a second signal would cut the cleanup short
    _stopping = signum
    if _busy:
        raise KeyboardInterrupt
    os._exit(128 + signum)


def _watch_parent(ppid):
    while os.getppid() == ppid:
        time.sleep(PARENT_POLL_SECONDS)
    os.kill(os.getpid(), signal.SIGTERM)


def _worker_init(threads):
    os.environ["BAKE_THREADS"] = str(threads)
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(sig, _worker_signal)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), name="bake-batch-parent", daemon=True).start()


def _worker_run(item):
    """run_item in a worker process: an interruption removes what the item was writing and ends the worker."""
    global _busy
    _busy = True
    try:
        return run_item(item)
    except KeyboardInterrupt:
        from bake import fileio

        fileio.remove_live()
        os._exit(128 + (_stopping or signal.SIGINT))
    finally:
        _busy = False


def _stop_workers(pool):
    """SIGTERM to every worker still alive (they unwind as above), so that none runs on after us."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            if proc.is_alive():
                proc.terminate()
        except (OSError, ValueError, AttributeError):
            pass


def run_item(item):
    """One config (or config x environment) -> a result row. Never raises (rows carry errors)."""
    from bake.pipeline import config as C
    from bake.pipeline import scheduler

    t0 = time.perf_counter()
    row = {"item": item["label"], "config": item["config"], "env": item.get("env"), "ok": False, "status": "failed",
           "error": None}
    try:
        cfg = C.load(item["config"], output_dir=item.get("out"), source_override=item.get("env"))
        res = scheduler.run(cfg, cache=item.get("cache_dir"), jobs=1, force=item.get("force", False))
        row.update(ok=True, status="ok", output_dir=str(res.output_dir), manifest=str(res.manifest),
                   computed=len(res.computed), cached=len(res.cached), written=len(res.written))
    except BakeError as exc:
        row["error"] = exc.line()
    except Exception as exc:  # a bug, not bad input: keep the batch going and report it
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return row


def _not_run(item):
    return {"item": item["label"], "config": item["config"], "env": item.get("env"), "ok": False, "status": "not run",
            "skipped": True, "error": NOT_RUN, "seconds": 0.0}


def _cluster_option(ctx, param, value):
    """--cluster local[:N] -> ("local", N or None); a bad value is a usage error."""
    if value is None:
        return None
    from bake.pipeline.distributed import parse_cluster

    try:
        return ("local", parse_cluster(value))
    except BakeError as exc:
        raise click.BadParameter(exc.what, ctx=ctx, param=param) from None


# ------------------------------------------------------------------------------ validation
def _env_files(folder):
    """The environments in `folder`: regular files with an image extension, in name order. Hidden
    files (bake's own `.NAME.*.part.*` temporaries among them) are never inputs; anything else with
    an image extension that is not a regular file (a FIFO, a device) is refused: reading it would hang."""
    files = []
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") or p.suffix.lower() not in ENV_EXTS:
            continue
        if p.is_dir():
            continue  # a folder of faces is an input of a config, not of --envs
        if not p.is_file():
            raise BakeError(p, "is not a regular file (expected an environment image; a FIFO or device would hang)")
        files.append(p)
    return files


def _resolved(p):
    return Path(os.path.abspath(Path(p).expanduser())).resolve()


def _nested(a, b):
    return a == b or a.is_relative_to(b) or b.is_relative_to(a)


def _item_out(item):
    """The output folder `item` will write (its config's own when no --out), or None when its config
    does not load (the item then fails with that error)."""
    if item.get("out") is not None:
        return _resolved(item["out"])
    from bake.pipeline import config as C

    try:
        return _resolved(C.load(item["config"], source_override=item.get("env")).output_dir)
    except BakeError:
        return None


def check_items(items, report):
    """Refuse, before any work, items that would write into one folder (the same, or one inside
    another), and a report path inside an item's folder or naming an input."""
    outs = [(it, _item_out(it)) for it in items]
    for i, (a, pa) in enumerate(outs):
        for b, pb in outs[i + 1:]:
            if pa is not None and pb is not None and _nested(pa, pb):
                what = "the same output folder" if pa == pb else "nested output folders"
                raise BakeError("bake batch", f"{a.get('env') or a['config']} and {b.get('env') or b['config']} would write "
                                              f"{what} ({pa} and {pb}); expected one folder per item (set output_dir or --out)")
    rp = _resolved(report)
    for it, po in outs:
        if po is not None and rp.is_relative_to(po):
            raise BakeError(report, f"the batch report is inside the output folder {po} of {it['label']} "
                                    f"(expected a path outside every item's folder; see --report)")
        for inp in (it["config"], it.get("env")):
            if inp is not None and rp == _resolved(inp):
                raise BakeError(report, f"the batch report would overwrite the input {inp} (expected another --report)")


def items_for(configs, envs, config, out, cache_dir, force):
    items = []
    if envs:
        if configs:
            raise BakeError("--envs", "give either CONFIG files or --envs DIR --config C, not both")
        if not config:
            raise BakeError("--envs", "needs --config C (the config run over every environment)")
        folder = Path(envs)
        if not folder.is_dir():
            raise BakeError(folder, "is not a folder (expected a folder of environment images)")
        files = _env_files(folder)
        if not files:
            raise BakeError(folder, f"no environment images in it (expected files ending in {' '.join(ENV_EXTS)})")
        base = Path(out or "out/batch")
        for f in files:
            items.append({"label": f.stem, "config": str(config), "env": str(f.resolve()), "out": str(base / f.stem),
                          "cache_dir": cache_dir, "force": force})
    else:
        if config:
            raise BakeError("--config", "applies with --envs DIR only (list CONFIG files otherwise)")
        if not configs:
            raise BakeError("bake batch", "no CONFIG files (expected CONFIG... or --envs DIR --config C)")
        for c in configs:
            stem = Path(c).stem
            items.append({"label": stem, "config": str(c), "out": str(Path(out) / stem) if out else None,
                          "cache_dir": cache_dir, "force": force})
    seen = {}
    for it in items:
        other = seen.setdefault(it["label"], it)
        if other is not it:
            a, b = other.get("env") or other["config"], it.get("env") or it["config"]
            raise BakeError("bake batch", f"{a} and {b} have the same name {it['label']!r}, so they would write one "
                                          f"folder (expected distinct names; rename one)")
    return items


def table(rows):
    w = max([4] + [len(r["item"]) for r in rows])
    lines = [f"{'item':<{w}}  {'status':<8}{'computed':>9}{'cached':>8}{'seconds':>9}  detail"]
    for r in rows:
        status = {"ok": "ok", "not run": "not run"}.get(r.get("status"), "FAILED")
        detail = r.get("output_dir", "") if r["ok"] else (r["error"] or "")
        lines.append(f"{r['item']:<{w}}  {status:<8}{r.get('computed', '-'):>9}{r.get('cached', '-'):>8}"
                     f"{r['seconds']:>9.2f}  {detail}")
    return "\n".join(lines)


@click.command(name="batch")
@click.argument("configs", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--envs", type=click.Path(file_okay=False), default=None, help="Folder of environments to run --config over.")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="With --envs: the config (its only source is replaced by each environment).")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=None, help="Worker processes (default: all cores).")
@click.option("--keep-going", "-k", is_flag=True, help="Run every item even after a failure.")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Output root: <out>/<item> per item (default: each config's own; out/batch with --envs).")
@click.option("--report", "report", type=click.Path(dir_okay=False), default=None,
              help="JSON report (default <out>/batch-report.json, or out/batch-report.json).")
@click.option("--force", is_flag=True, help="Recompute every node of every item.")
@click.option("--scheduler", "scheduler", metavar="ADDRESS", default=None,
              help="Run the product graphs on an existing Dask cluster (tcp://HOST:PORT; needs a cache folder "
                   "every worker sees).")
@click.option("--cluster", "cluster", metavar="local[:N]", default=None, callback=_cluster_option,
              help="Run the product graphs on a Dask LocalCluster of N worker processes (default: all cores).")
@cache_option
@log_options
def command(configs, envs, config, jobs, keep_going, out, report, force, scheduler, cluster, cache_dir, log_format,
            quiet):
    """Run many configs, or one config over a folder of environments, in parallel."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    from bake.fileio import write_text
    from bake.progress import Reporter, choose_mode
    from bake.runtime import thread_count

    if scheduler is not None and cluster is not None:
        raise click.UsageError("give --scheduler ADDRESS or --cluster local[:N], not both")
    if jobs is not None and (scheduler is not None or cluster is not None):
        raise click.UsageError("--jobs sets the local pool; with Dask the workers are --cluster local:N's "
                               "(or the existing cluster's)")
    forkserver = False
    if cluster is not None:  # its workers' forkserver imports Dask, bake and warp while the items are checked
        from bake.pipeline.distributed import remove_forkserver_folder, start_forkserver

        forkserver = start_forkserver()
    try:
        items = items_for(configs, envs, config, out, cache_dir, force)
        report = Path(report) if report else Path(out or "out") / "batch-report.json"
        check_items(items, report)
    except BaseException:
        if forkserver:
            remove_forkserver_folder()
        raise
    rep = Reporter(choose_mode(log_format, quiet))
    dask = None
    if scheduler is not None or cluster is not None:
        from bake.pipeline import distributed

        dask = distributed.Cluster(scheduler=scheduler, workers=None if scheduler else cluster[1])
        jobs = dask.workers
        rep.line(f"bake batch: {len(items)} item(s), {jobs} worker(s) on {dask.describe()}", event_kind="start",
                 items=len(items), jobs=jobs, dask=dask.describe())
    else:
        cores = thread_count()
        jobs = min(jobs or cores, len(items))
        rep.line(f"bake batch: {len(items)} item(s), {jobs} worker(s)", event_kind="start", items=len(items), jobs=jobs)
    t0 = time.perf_counter()
    rows = {}

    def record(row):
        rows[row["item"]] = row
        status = "ok" if row["ok"] else "FAILED"
        rep.line(f"bake batch: {row['item']} {status} in {row['seconds']:.2f} s" + ("" if row["ok"] else f": {row['error']}"),
                 event_kind="item", **{k: row.get(k) for k in ("item", "ok", "error", "seconds")})

    stop = False
    if dask is not None:
        try:
            distributed.run_batch(dask, items, cache_dir=cache_dir, keep_going=keep_going, record=record)
        finally:
            dask.close()
    elif jobs == 1:
        for it in items:
            if stop:
                break
            record(run_item(it))
            stop = not rows[it["label"]]["ok"] and not keep_going
    else:
        threads = max(1, cores // jobs)
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_worker_init,
                                   initargs=(threads,))
        try:
            futures = {pool.submit(_worker_run, it): it for it in items}
            for fut in as_completed(futures):
                if fut.cancelled():  # stopped after a failure before it started: reported `not run` below
                    continue
                it = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # the worker process died (killed, out of memory)
                    row = {**_not_run(it), "status": "failed", "skipped": False, "error":
                           f"worker process ended before the item finished ({type(exc).__name__}: {exc})"}
                record(row)
                if not row["ok"] and not keep_going and not stop:
                    stop = True
                    for f in futures:
                        f.cancel()
        except BaseException:  # interrupted (Ctrl-C, SIGTERM): the workers stop too, cleaning up their writes
            _stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    ordered = [rows.get(it["label"]) or _not_run(it) for it in items]
    counts = {s: sum(r.get("status") == s for r in ordered) for s in ("ok", "failed", "not run")}
    failed = [r for r in ordered if r.get("status") == "failed"]
    doc = {"items": ordered, "ok": counts["ok"], "failed": counts["failed"], "not_run": counts["not run"], "jobs": jobs,
           "seconds": round(time.perf_counter() - t0, 3)}
    if dask is not None:
        doc["dask"] = {"cluster": dask.kind, "address": dask.address, "workers": dask.workers,
                       "allowed_failures": dask.allowed_failures, "timeline": dask.timeline}
    report.parent.mkdir(parents=True, exist_ok=True)
    write_text(report, json.dumps(doc, indent=1) + "\n")
    if not quiet:
        click.echo(table(ordered))
        click.echo(f"{doc['ok']} ok, {doc['failed']} failed, {doc['not_run']} not run in {doc['seconds']:.2f} s; "
                   f"report: {report}")
    if failed:
        more = f" ({counts['not run']} not run)" if counts["not run"] else ""
        raise BakeError("bake batch", f"{len(failed)} of {len(ordered)} failed{more}: " + "; ".join(
            f"{r['item']} ({r['error']})" for r in failed))
