"""bake batch: many configs, or one config over a folder of environments, on all local cores.

    bake batch configs/*.toml --keep-going
    bake batch --envs hdris/ --config configs/default.toml --out out/hdris

Each item is one `bake run` (bake/graph.py) in a worker process sharing the product cache; the
kernels of each worker get cores / jobs threads. A summary table goes to stdout, a JSON report to
--report (default <out>/batch-report.json); the exit status is 1 and the failures are listed when
any item failed. Without --keep-going the first failure stops the items not yet started.
"""

import json
import os
import time
from pathlib import Path

import click

from bake.commands.run import cache_option, log_options
from bake.errors import BakeError

ENV_EXTS = (".exr", ".hdr", ".pfm", ".tif", ".tiff", ".png", ".jpg", ".jpeg")


def _worker_init(threads):
    os.environ["BAKE_THREADS"] = str(threads)


def run_item(item):
    """One config (or config x environment) -> a result row. Never raises (rows carry errors)."""
    from bake import config as C
    from bake import graph

    t0 = time.perf_counter()
    row = {"item": item["label"], "config": item["config"], "env": item.get("env"), "ok": False, "error": None}
    try:
        cfg = C.load(item["config"], output_dir=item.get("out"), source_override=item.get("env"))
        res = graph.run(cfg, cache=item.get("cache_dir"), jobs=1, force=item.get("force", False))
        row.update(ok=True, output_dir=str(res.output_dir), manifest=str(res.manifest), computed=len(res.computed),
                   cached=len(res.cached), written=len(res.written))
    except BakeError as exc:
        row["error"] = exc.line()
    except Exception as exc:  # a bug, not bad input: keep the batch going and report it
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return row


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
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in ENV_EXTS)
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
    labels = [i["label"] for i in items]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise BakeError("bake batch", f"two items would write the same folder: {', '.join(dup)} (rename one)")
    return items


def table(rows):
    w = max([4] + [len(r["item"]) for r in rows])
    lines = [f"{'item':<{w}}  {'status':<8}{'computed':>9}{'cached':>8}{'seconds':>9}  detail"]
    for r in rows:
        status = "ok" if r["ok"] else ("skipped" if r.get("skipped") else "FAILED")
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
@cache_option
@log_options
def command(configs, envs, config, jobs, keep_going, out, report, force, cache_dir, log_format, quiet):
    """Run many configs, or one config over a folder of environments, in parallel."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from bake.fileio import write_text
    from bake.progress import Reporter, choose_mode
    from bake.runtime import thread_count

    items = items_for(configs, envs, config, out, cache_dir, force)
    cores = thread_count()
    jobs = min(jobs or cores, len(items))
    rep = Reporter(choose_mode(log_format, quiet))
    rep.line(f"bake batch: {len(items)} item(s), {jobs} worker(s)", event_kind="start", items=len(items), jobs=jobs)
    t0 = time.perf_counter()
    rows = {}

    def record(row):
        rows[row["item"]] = row
        status = "ok" if row["ok"] else "FAILED"
        rep.line(f"bake batch: {row['item']} {status} in {row['seconds']:.2f} s" + ("" if row["ok"] else f": {row['error']}"),
                 event_kind="item", **{k: row.get(k) for k in ("item", "ok", "error", "seconds")})

    stop = False
    if jobs == 1:
        for it in items:
            if stop:
                break
            record(run_item(it))
            stop = not rows[it["label"]]["ok"] and not keep_going
    else:
        threads = max(1, cores // jobs)
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_worker_init,
                                 initargs=(threads,)) as pool:
            futures = {pool.submit(run_item, it): it for it in items}
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                record(fut.result())
                if not rows[futures[fut]["label"]]["ok"] and not keep_going and not stop:
                    stop = True
                    for f in futures:
                        f.cancel()
    ordered = []
    for it in items:
        ordered.append(rows.get(it["label"]) or {"item": it["label"], "config": it["config"], "env": it.get("env"), "ok": False,
                                                  "skipped": True, "error": "not run (an earlier item failed; use --keep-going)",
                                                  "seconds": 0.0})
    failed = [r for r in ordered if not r["ok"]]
    doc = {"items": ordered, "ok": len(ordered) - len(failed), "failed": len(failed), "jobs": jobs,
           "seconds": round(time.perf_counter() - t0, 3)}
    report = Path(report) if report else Path(out or "out") / "batch-report.json"
    report.parent.mkdir(parents=True, exist_ok=True)
    write_text(report, json.dumps(doc, indent=1) + "\n")
    if not quiet:
        click.echo(table(ordered))
        click.echo(f"{doc['ok']} ok, {doc['failed']} failed in {doc['seconds']:.2f} s; report: {report}")
    if failed:
        raise BakeError("bake batch", f"{len(failed)} of {len(ordered)} failed: " + "; ".join(
            f"{r['item']} ({r['error']})" for r in failed))
