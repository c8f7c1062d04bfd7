"""bake schema: print the JSON Schema of run configs (bake/pipeline/schema/config.schema.json), e.g. for an
editor's TOML language server (taplo: `#:schema ./config.schema.json`)."""

import json

import click


@click.command(name="schema")
def command():
    """Print the JSON Schema every config is validated against."""
    from bake.pipeline.config import schema

    click.echo(json.dumps(schema(), indent=2))
