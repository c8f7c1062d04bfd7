"""bake schema: print the JSON Schema of run configs (generated from the product registry by
bake.pipeline.schema; bake/pipeline/schema/config.schema.json is its committed copy), e.g. for an
editor's TOML language server (taplo: `#:schema ./config.schema.json`). --write regenerates that file."""

import click


@click.command(name="schema")
@click.option("--write", "write", is_flag=True, help="Regenerate bake/pipeline/schema/config.schema.json instead of printing.")
def command(write):
    """Print the JSON Schema every config is validated against."""
    from bake.pipeline import schema

    if write:
        changed = schema.write()
        click.echo(f"{schema.PATH}: {'regenerated' if changed else 'up to date'}")
        return
    click.echo(schema.text(), nl=False)
