"""report.md: the report's numbers as Markdown tables, with the figures beside them."""

from bake.analysis.report.common import fmt_number as _fmt


def _cell(text):
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|")


def _secs(x):
    return f"{x:.3g}"


def _params(p):
    skip = {"samples_per_level", "source_size_time"}
    return ", ".join(f"{k}={v}" for k, v in p.items() if k not in skip)


def _extra_keys(settings):
    keys = []
    for s in settings:
        for k, v in s["error"].items():
            if k not in ("value", "per_mip") and k not in keys and isinstance(v, (int, float)):
                keys.append(k)
    return keys


def machine_line(m):
    la, le = m.get("load_average_start"), m.get("load_average_end")
    load = f"load average {la[0]:.2f} at start, {le[0]:.2f} at end" if la and le else "load unknown"
    v = m["versions"]
    return (f"{m['date']}, {m['platform']}, {m['cpu_count']} CPUs ({m['threads']} bake threads), {load}; "
            f"python {v['python']}, numpy {v['numpy']}, warp {v.get('warp')}, matplotlib {v.get('matplotlib')}, "
            f"bake {v['bake']}")


def _others(errors):
    return ", ".join(f"{k} {_fmt(v)}" for k, v in errors.items() if isinstance(v, float))


def presets_table(report):
    lines = ["| product | env | preset | setting | error | metric | other errors | seconds |",
             "|---|---|---|---|---:|---|---|---:|"]
    for p in report["presets"]["measured"]:
        lines.append(f"| {p['product']} | {p['env'] or '-'} | **{p['preset']}** | {p['setting']} | {_fmt(p['error'])} | "
                     f"{_cell(p['error_metric'].split(' vs ')[0])} | {_others(p.get('errors', {}))} | {_secs(p['seconds'])} |")
    return "\n".join(lines)


def render(report):
    m = report["machine"]
    out = [f"# bake report (--size {report['size']})", "",
           f"Machine: {machine_line(m)}. The machine is shared: times are noisy (best of N per setting); "
           "errors are deterministic (identical run to run).", "",
           f"Environments: {', '.join(report['envs'])}.", "", "## Presets", ""]
    for k, v in report["presets"]["definitions"].items():
        out.append(f"- **{k}**: {v}")
    out += ["", presets_table(report), ""]
    for rec in report["products"]:
        out += [f"## {rec['product']}" + (f" — {rec['env']}" if rec["env"] else ""), "",
                f"- error: {rec['error_metric']}", f"- reference: {rec['reference']}", f"- time: {rec['time']}"]
        for k in ("probes", "lights"):
            if k in rec:
                out.append(f"- {k}: {rec[k]}")
        out.append("")
        extra = _extra_keys(rec["settings"])
        out.append("| setting | preset | parameters | error | " + " | ".join(extra) + " | seconds | Pareto |")
        out.append("|---|---|---|---:|" + "---:|" * len(extra) + "---:|:-:|")
        for s in rec["settings"]:
            cells = [_fmt(s["error"].get(k)) if isinstance(s["error"].get(k), float) else str(s["error"].get(k, "-"))
                     for k in extra]
            out.append(f"| {s['id']} | {s['preset'] or ''} | {_params(s['params'])} | {_fmt(s['error']['value'])} | "
                       + " | ".join(cells) + f" | {_secs(s['seconds'])} | {'yes' if s.get('pareto') else ''} |")
        out.append("")
        for f in rec.get("figures", []):
            out += [f"![{f}]({f})", ""]
    out += ["## Area lights", ""]
    area = report["area_lights"]
    if not area.get("available"):
        out += [f"Not in this report: {area.get('reason')}.", ""]
    else:
        gt = area.get("ground_truth")
        if isinstance(gt, dict):
            out.append(f"- ground truth: {gt.get('method', _describe(gt))}")
            if isinstance(gt.get("self_error"), dict):
                se = gt["self_error"]
                out.append(f"- its own error: {se.get('measure', '')} median {_fmt(se.get('median'))}, "
                           f"max {_fmt(se.get('max'))}")
        elif gt is not None:
            out.append(f"- ground truth: {gt}")
        if area.get("error_measure"):
            out.append(f"- error: {area['error_measure']}")
        out += ["", "| approximation | light | BRDF | median | p90 | max | seconds per shade |",
                "|---|---|---|---:|---:|---:|---:|"]
        for a in area.get("approximations", []):
            e = a.get("error", {})
            t = a.get("seconds_per_shade", a.get("seconds"))
            out.append(f"| {a.get('name')} | {a.get('light')} | {a.get('brdf', '-')} | {_fmt(e.get('median'))} | "
                       f"{_fmt(e.get('p90'))} | {_fmt(e.get('max'))} | {_fmt(t)} |")
        out.append("")
    out += ["## BC6H (what each encoder profile costs)", ""]
    from bake.analysis.report import bc6h as bc6h_section

    out += bc6h_section.markdown(report.get("bc6h", {"available": False, "reason": "not in this report"}))
    out += ["## Beyond the split sum (sun extraction, fitted lookup)", ""]
    from bake.analysis.report import split_sum as split_section

    out += split_section.markdown(report.get("split_sum", {"available": False, "reason": "not in this report"}))
    out += ["## Specular: error against time per class (sky, sun, interior)", ""]
    from bake.analysis.report import specular_classes

    out += specular_classes.markdown(report.get("specular_classes", {"available": False, "reason": "not in this report"}))
    out += ["## Preview", ""]
    pv = report["preview"]
    out += [f"![preview]({pv['figure']})" if pv.get("figure") else f"No preview: {pv.get('reason')}.", ""]
    return "\n".join(out)


def _describe(d):
    if isinstance(d, dict):
        return "; ".join(f"{k}: {v}" for k, v in d.items() if not isinstance(v, (list, dict)))
    return str(d)


def readme_table(report):
    """The presets' measured error and time as one README-ready table, with the machine line."""
    short = {"specular": "mean rel. RMSE per mip vs exact convolution",
             "dfg": "max abs error of A, B read bilinearly (node error in brackets)",
             "irradiance": "rel. RMSE of E vs exact irradiance",
             "ltc": "median rel. error of shaded square lights vs brute force",
             "lightmap": "rel. RMSE of texel irradiance vs the closed form"}
    lines = ["| product | input | preset | setting | error | measure | seconds |", "|---|---|---|---|---:|---|---:|"]
    for p in report["presets"]["measured"]:
        err = _fmt(p["error"])
        if p["product"] == "dfg" and "node_max" in p.get("errors", {}):
            err += f" ({_fmt(p['errors']['node_max'])})"
        env = (p["env"] or "-").split("/")[-1]
        lines.append(f"| {p['product']} | {env} | **{p['preset']}** | {p['setting']} | {err} | "
                     f"{short.get(p['product'], p['error_metric'])} | {_secs(p['seconds'])} |")
    return "\n".join(lines) + f"\n\nMachine: {machine_line(report['machine'])}."


DOCS_INTRO = """# What accuracy costs: `bake report`

```
bake report [--env IN ...] [--size small|full] [--json-only] OUT_DIR
```

For each product the quality knobs are swept; every setting's error is measured against an exact
(or a much more accurate) reference, and its time on this machine. OUT_DIR receives
`report.json` (every number, the machine, versions, thread count, load, date), `report.md`
(tables and figures), error-versus-time plots (log-log, Pareto front marked, presets labelled)
and image panels (reference | baked | error heat map) for specular and irradiance, plus the
area-light approximations of `bake.analysis.arealights` and a `bake preview` image when those modules
are present. The default input is the built-in `procedural:sky`, so it runs with nothing
downloaded. `--size small` runs in CI (tests/analysis/test_report.py); `--size full` gives the figures
below. Errors are deterministic (identical run to run and for any `$BAKE_THREADS`); times are
best of N on a shared machine.

| product | knobs swept | error | reference |
|---|---|---|---|
| specular | samples 8..768 (filtered IS), working source 1x / 2x, plain IS (lod bias -100, no lights) 96..6144 | mean over mips 1.. of the solid-angle-weighted relative RMSE | `quality="reference"`, the exact convolution (32 chain from a 64 source in `full`) |
| irradiance | SH order 1-4 x window (none / hanning / lanczos / auto), ambient cube, sky/ground, AHD, HL2, H-basis 4/6, SG 6/12/24, exact cube maps 4-16 | relative RMSE of E over 24x24-per-face normals (hemispherical bases over their hemisphere) | the exact cosine convolution of every texel (`bake.products.irradiance`) |
| dfg | quadrature evaluations 48..12288 at 128x128; table size 16..256 at 768 | max abs error of A, B read bilinearly at 33x33 off-grid points (node error listed too) | the product's own Gauss-Legendre rule at 49152 evaluations (128 nodes per axis), agreeing with the 96-node rule to {dfg_check} |
| ltc | table size 8..64 | median relative error of LTC-shaded square lights (p90, max listed) at off-grid (roughness, n.v) | brute-force GGX over each light's area (composite collapsed Gauss-Legendre, bake/analysis/report/polygon.py), converged to {ltc_check} relative (its change at 2x the panels, every third light) |
| lightmap | samples per texel 16..2048 (Sobol; random as a control), four bases | relative RMSE of texel irradiance over the lightmapped texels, beside the bake's own standard-error estimate (measured / estimated stated) | closed forms at the bake's own sub-sample points: the open box's floor pi L F (Lambert's polygon form factor), two rooms (sun + sky through a skylight; the closed room's leak, exactly 0), a point light over a plane |

Specular times are for a full 128 cube chain from a 256 working source (the exact reference row:
its 32 chain); DFG and LTC times are whole table builds; irradiance times are the fit of one
basis (SH projection included; the exact grid irradiance the least-squares bases fit to is
not).
"""


def docs_page(report):
    """docs/report.md from a `--size full` report.json."""
    checks = {f"{r['product']}_check": f"{r['reference_check']:.1e}" for r in report["products"]
              if "reference_check" in r}
    out = [DOCS_INTRO.format(ltc_check=checks.get("ltc_check", "-"), dfg_check=checks.get("dfg_check", "-")),
           "## Presets on this machine", "",
           f"From `bake report --size full {' '.join('--env ' + e for e in report['envs'])} OUT_DIR`.", "",
           readme_table(report), ""]
    m = report["machine"]
    la, le = m.get("load_average_start"), m.get("load_average_end")
    if la and le and m.get("cpu_count") and max(la[0], le[0]) > m["cpu_count"]:
        lo, hi = sorted((la[0], le[0]))
        out += [f"The run shared the machine: a load average of {lo:.1f}-{hi:.1f} on {m['cpu_count']} CPUs, i.e. "
                f"{lo / m['cpu_count']:.1f}-{hi / m['cpu_count']:.1f} runnable threads per core, so the times are up "
                "to that much slower than on an idle machine, and settings timed at different moments saw different "
                "loads (ratios between neighbouring settings hold better than absolute times). The errors do not "
                "depend on the load.", ""]
    for k, v in report["presets"]["definitions"].items():
        out.append(f"- **{k}**: {v}")
    out += ["", "## Pareto fronts", "",
            "The settings no other setting beats in both error and time, fastest first.", ""]
    for rec in report["products"]:
        front = sorted((s for s in rec["settings"] if s.get("pareto")), key=lambda s: s["seconds"])
        env = f" ({rec['env'].split('/')[-1]})" if rec["env"] else ""
        out.append(f"- **{rec['product']}{env}**: " + "; ".join(
            f"{s['id']}{' [' + s['preset'] + ']' if s['preset'] else ''} {_fmt(s['error']['value'])} in {_secs(s['seconds'])} s"
            for s in front))
    area = report.get("area_lights", {})
    if area.get("available"):
        out += ["", "## Area lights", "", f"Error: {area.get('error_measure', '')}.", "",
                "| approximation | light | BRDF | median | p90 | max | seconds per shade |", "|---|---|---|---:|---:|---:|---:|"]
        for a in area.get("approximations", []):
            e = a.get("error", {})
            out.append(f"| {a.get('name')} | {a.get('light')} | {a.get('brdf', '-')} | {_fmt(e.get('median'))} | "
                       f"{_fmt(e.get('p90'))} | {_fmt(e.get('max'))} | {_fmt(a.get('seconds_per_shade'))} |")
    if report.get("bc6h", {}).get("available"):
        from bake.analysis.report import bc6h as bc6h_section

        out += ["", "## BC6H", ""] + bc6h_section.markdown(report["bc6h"])
    if report.get("specular_classes", {}).get("available"):
        from bake.analysis.report import specular_classes

        out += ["", "## Error against time per class", ""] + specular_classes.docs(report["specular_classes"])
    out += ["", "Regenerate this page from a full run's JSON:", "",
            "```sh",
            "bake report --size full out/report",
            "python -c \"import json, bake.analysis.report.markdown as m; "
            "print(m.docs_page(json.load(open('out/report/report.json'))), end='')\" > docs/report.md",
            "```", ""]
    return "\n".join(out)
