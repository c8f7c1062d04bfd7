"""bake plan CONFIG: every product the config's scene needs, with the reason, and every product it
skips, with the reason (bake/pipeline/planner.py). For a config without a [scene], its listed products."""

import json

import click


@click.command(name="plan")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the decisions as JSON.")
def command(config, as_json):
    """Print what CONFIG will bake and why, and what it skips and why."""
    from bake.pipeline import config as C

    cfg = C.load(config)
    rows = [d.as_dict() for d in cfg.plan]
    if not cfg.plan:  # explicit products: each is needed because it is listed
        rows = [{"name": n, "kind": p["type"], "needed": True, "reason": "listed in [products]", "settings": p}
                for n, p in cfg.products.items()]
        rows += [{"name": n, "kind": "output", "needed": True, "reason": f"listed in [outputs] (target {o['target']})",
                  "settings": o} for n, o in cfg.outputs.items()]
    if as_json:
        click.echo(json.dumps({"config": cfg.name, "decisions": rows}, indent=1))
        return
    need = [r for r in rows if r["needed"]]
    skip = [r for r in rows if not r["needed"]]
    click.echo(f"{cfg.name}: {len(need)} needed, {len(skip)} skipped")
    width = max(len(r["name"]) for r in rows)
    for r in need:
        out = r["settings"].get("output") or r["settings"].get("path") or ""
        click.echo(f"  + {r['name']:<{width}}  {r['reason']}" + (f"  -> {out}" if out else ""))
    for r in skip:
        click.echo(f"  - {r['name']:<{width}}  {r['reason']}")
