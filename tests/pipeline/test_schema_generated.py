"""The committed config schema (bake/pipeline/schema/config.schema.json) is generated: it equals
bake.pipeline.schema.generate(), and its enums are the constants the code checks against."""

import json

from bake import products
from bake.pipeline import schema


def test_committed_schema_equals_generated():
    committed = schema.PATH.read_text(encoding="utf-8")
    assert committed == schema.text(), "config.schema.json is stale: run `bake schema --write`"


def test_enums_come_from_the_constants():
    from bake.ingest import FROM_CHOICES, NONFINITE_POLICIES
    from bake.products import specular, dfg
    from bake.writers.envmap import TARGETS
    from bake.writers.packing import OVERRANGE_POLICIES

    d = json.loads(schema.text())["$defs"]
    assert d["source"]["properties"]["from"]["enum"] == list(FROM_CHOICES)
    assert d["source"]["properties"]["nonfinite"]["enum"] == list(NONFINITE_POLICIES)
    assert d["convert"]["properties"]["to"]["enum"] == list(TARGETS)
    assert d["specular"]["properties"]["lobe"]["enum"] == list(specular.LOBES)
    assert d["specular"]["properties"]["mapping"]["enum"] == list(specular.MAPPINGS)
    assert d["dfg"]["properties"]["kind"]["enum"] == list(dfg.KINDS)
    assert d["product"]["properties"]["type"]["enum"] == list(products.registry())
    for name in ("convert", "specular", "irradiance"):
        assert d[name]["properties"]["overrange"]["enum"] == list(OVERRANGE_POLICIES)


def test_bake_schema_prints_the_generated_schema(capsys):
    from click.testing import CliRunner

    from bake.cli.commands.schema import command

    out = CliRunner().invoke(command, [])
    assert out.exit_code == 0 and json.loads(out.output) == schema.generate()
