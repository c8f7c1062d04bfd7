"""`bake report`: what accuracy costs in time, measured on this machine.

For each product of the registry (bake.products) whose PRODUCT names a report module, that
module's `measure(envs, labels, size, draw, say)` sweeps its quality knobs and measures every
setting's error against an exact (or a much more accurate) reference and its time:

  specular    samples per texel, source resolution, plain importance sampling  (report/specular.py)
  irradiance  SH order x window, ambient cube, sky/ground, AHD, HL2, H-basis, SG, exact maps
                                                                              (report/irradiance.py)
  dfg         table size x quadrature budget, node and bilinear-read errors    (report/dfg.py)
  ltc         table size, LTC-shaded square lights vs brute force              (report/ltc.py)
  area lights the approximations of bake.analysis.arealights, when that module is present
  bc6h        per BC6H encoder profile: encode time and error per level          (report/bc6h.py)
  split_sum   the preview's error: plain / sun extracted / fitted lookup / both   (report/split_sum.py)
  specular_classes  specular error against time per panorama class (sky, sun, interior), each
              method tried for the bright texels               (report/specular_classes.py)

`run()` computes everything first and writes nothing until it has all of it (no partial output);
`write()` then writes report.json (every number), report.md and the PNG figures. Numbers other
than times are deterministic: every sweep uses fixed sample patterns, quadratures and seeds.
"""

import datetime
import json
import os
import platform
import sys

from bake.errors import ConfigError
from bake.analysis.report.common import SIZES

SCHEMA_VERSION = 1


def machine():
    """Facts of the machine and software a timing belongs to."""
    import numpy

    from bake import __version__, runtime

    versions = {"bake": __version__, "python": platform.python_version(), "numpy": numpy.__version__}
    for mod in ("warp", "matplotlib", "scipy"):
        try:
            versions[mod] = __import__(mod).__version__
        except Exception:  # a missing optional package is a fact, not a failure
            versions[mod] = None
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "cpu_count": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "threads": runtime.thread_count(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "versions": versions,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "load_average_start": list(load) if load else None,
    }


def _area_lights(size):
    """bake.analysis.arealights.evaluate(size), or why it is not in this report."""
    try:
        import importlib

        mod = importlib.import_module("bake.analysis.arealights")
    except ImportError as exc:
        return {"available": False, "reason": f"bake.analysis.arealights is not importable ({exc})"}
    try:
        out = mod.evaluate(size)
        json.dumps(out)
    except Exception as exc:  # their failure must not lose the rest of the report; it is stated
        return {"available": False, "reason": f"bake.analysis.arealights.evaluate({size!r}) raised {type(exc).__name__}: {exc}"}
    return {"available": True, **out}


def _bc6h(envs, labels, size):
    """bake.analysis.report.bc6h.measure, or why it is not in this report (the encoder missing)."""
    try:
        from bake.analysis.report import bc6h

        return bc6h.measure(envs, labels, size)
    except ImportError as exc:
        return {"available": False, "reason": f"the BC6H encoder is not importable ({exc})"}


# bake preview's settings in the report: "small" keeps it to a few seconds
PREVIEW = {"small": dict(size=24, columns=6, samples=64, spec_size=32), "full": {}}


def _preview(env, size):
    """bake.analysis.preview.render(env) when present: (PNG bytes, its numbers) or (None, the reason)."""
    try:
        import importlib

        mod = importlib.import_module("bake.analysis.preview")
        render, figure, summary = mod.render, mod.figure, mod.summary
    except (ImportError, AttributeError) as exc:
        return None, {"figure": None, "reason": f"bake.analysis.preview is not available ({exc})"}
    try:
        from bake.analysis.report.plots import _png

        result = render(env, **PREVIEW[size])
        return _png(figure(result)), {"figure": "preview.png", **summary(result)}
    except Exception as exc:  # stated in the report, which still completes
        return None, {"figure": None, "reason": f"bake.analysis.preview raised {type(exc).__name__}: {exc}"}


def _split_sum(envs, labels, size):
    """bake.analysis.report.split_sum.measure, or why it is not in this report."""
    try:
        from bake.analysis.report import split_sum

        return split_sum.measure(envs, labels, size)
    except Exception as exc:  # stated in the report, which still completes
        return {"available": False, "reason": f"{type(exc).__name__}: {exc}"}


PRESET_DEFINITIONS = {
    "specular": "bake.products.specular.QUALITY: draft / production = samples per texel S * 2^(8 r - 2) at a "
                "level of roughness r (GGX; the same roughness gets the same count in any chain), reference = "
                "the exact convolution",
    "dfg": "bake.pipeline.config.QUALITY_PRESETS dfg_samples (quadrature evaluations per texel) at the report's DFG "
           "preset size",
    "irradiance": "no quality presets; 'default' is what bake irradiance / a run config bake when nothing is asked (sh2, no window)",
    "ltc": "no quality presets; 'default' is bake ltc's default size (64)",
    "lightmap": "bake.pipeline.presets lightmap_samples: draft / production / reference = samples per texel and "
                "estimator (64 / 256 / 2048)",
}


def presets(products):
    out = []
    for rec in products:
        for s in rec["settings"]:
            if s.get("preset"):
                out.append({"product": rec["product"], "env": rec["env"], "preset": s["preset"], "setting": s["id"],
                            "error": s["error"]["value"], "error_metric": rec["error_metric"], "seconds": s["seconds"],
                            "errors": {k: v for k, v in s["error"].items() if k not in ("value", "per_mip")},
                            "params": s["params"]})
    return out


# the report's sections besides the products' sweeps (each product's is its registry name)
SECTIONS = ("area_lights", "bc6h", "preview", "split_sum", "specular_classes")


def section_names():
    """Every name `--only` takes: the products with a sweep (derived from the registry), then SECTIONS."""
    from bake.products import registry

    return [n for n, p in registry().items() if p.report] + list(SECTIONS)


def run(envs, size="small", labels=None, progress=None, draw=True, only=None):
    """Measure everything (or the sections named in `only`: section_names()); returns (report dict,
    {file name: PNG bytes}). `draw=False` skips the figures (and matplotlib): the numbers are the
    same. A section left out says so in the report."""
    if size not in SIZES:
        raise ConfigError("--size", f"unknown size {size!r} (expected one of {', '.join(SIZES)})")
    if only:
        bad = [n for n in only if n not in section_names()]
        if bad:
            raise ConfigError("--only", f"unknown section {bad[0]!r} (expected one of {', '.join(section_names())})")
    wanted = (lambda name: not only or name in only)
    skipped = {"available": False, "reason": "not in this report (--only)"}
    import importlib

    from bake.analysis.report import plots
    from bake.products import registry

    say = progress or (lambda msg: None)
    labels = labels or [e.meta.get("source", f"env{i}") for i, e in enumerate(envs)]
    facts = machine()
    products, figures = [], {}
    for product in registry().values():  # each product names its sweep module; in the registry's order
        if not product.report or not wanted(product.name):
            continue
        for rec, figs in importlib.import_module(product.report).measure(envs, labels, size, draw, say):
            products.append(rec)
            figures.update(figs)
    for rec in products:
        title = f"{rec['product']}" + (f", {rec['env']}" if rec["env"] else "") + f" (--size {size})"
        if draw:
            figures[rec["figures"][0]] = plots.error_vs_time(rec, title)
    say("area lights")
    area = _area_lights(size) if wanted("area_lights") else skipped
    say("bc6h")
    bc6h = _bc6h(envs, labels, size) if wanted("bc6h") else skipped
    say("preview")
    if not wanted("preview"):
        preview_png, preview = None, {"figure": None, "reason": "not in this report (--only)"}
    else:
        preview_png, preview = _preview(envs[0], size) if draw else (None, {"figure": None, "reason": "--json-only"})
    if preview_png is not None:
        figures["preview.png"] = preview_png
    say("beyond the split sum")
    split = _split_sum(envs, labels, size) if wanted("split_sum") else skipped
    classes = skipped
    if wanted("specular_classes"):
        from bake.analysis.report import specular_classes

        classes, figs = specular_classes.measure(envs, labels, size, draw, say)
        figures.update(figs)
    if not draw:
        for rec in products:
            rec["figures"] = []
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    facts["load_average_end"] = list(load) if load else None
    report = {
        "schema": SCHEMA_VERSION, "size": size, "envs": labels, "machine": facts,
        "products": products,
        "presets": {"definitions": PRESET_DEFINITIONS, "measured": presets(products)},
        "area_lights": area,
        "bc6h": bc6h,
        "preview": preview,
        "split_sum": split,
        "specular_classes": classes,
    }
    return report, figures


def write(out_dir, report, figures, json_only=False):
    """Write report.json (+ report.md and the PNGs) into out_dir, each file atomically."""
    from pathlib import Path

    from bake.fileio import write_bytes, write_text
    from bake.analysis.report.markdown import render

    from bake.fileio import atomic_set

    out = Path(out_dir)
    files = [out / "report.json"]
    with atomic_set():  # the report's files are renamed into place together, or none is
        write_text(files[0], json.dumps(report, indent=1, sort_keys=False) + "\n")
        if not json_only:
            for name, data in figures.items():
                write_bytes(out / name, data)
                files.append(out / name)
            write_text(out / "report.md", render(report))
            files.append(out / "report.md")
    return [str(f) for f in files]


__all__ = ["run", "write", "machine", "presets"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit("use `bake report`")
