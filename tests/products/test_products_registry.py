"""The product registry (bake.products): discovered from the folders, each PRODUCT satisfying the
Product protocol; adding a product is one folder that touches no shared file."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import bake.products
from bake import products
from bake.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]

TOY = textwrap.dedent('''
    """A toy product for tests: a constant table of `size` x `size` texels."""
    from dataclasses import dataclass

    import numpy as np

    from bake.products import BaseProduct, setting


    class Toy(BaseProduct):
        name = "toy"
        rank = 50
        output_schema = {"type": "string", "pattern": "\\\\.json$"}

        @dataclass
        class Settings:
            size: int = setting(4, type="integer", minimum=1, maximum=64, help="Table width.")
            value: float = setting(0.5, type="number", help="The constant.")

        def validate(self, p, key, where, cfg):
            from bake.errors import ConfigError

            if p["value"] > p["size"]:
                raise ConfigError(where, f"{key}.value: {p['value']} is larger than the size (expected <= size)")

        def build(self, s, env):
            return {"table": np.full((s["size"], s["size"]), s["value"], np.float32)}, {"size": s["size"]}, None

        def write(self, out, arrays, meta, ws, source_label=None):
            from bake.writers import tables

            tables.write_json(out, {**meta, "table": arrays["table"]})


    PRODUCT = Toy()
''')


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """bake/products/toy/ as a folder in tmp_path, put on the products' search path."""
    folder = tmp_path / "search" / "toy"
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text(TOY)
    monkeypatch.setattr(bake.products, "__path__", [*bake.products.__path__, str(tmp_path / "search")])
    from bake.pipeline import config

    config.schema.cache_clear()
    yield tmp_path / "search"
    sys.modules.pop("bake.products.toy", None)
    config.schema.cache_clear()


TOY_FILES = textwrap.dedent('''
    """A toy product that reads an extra file (as a lightmap reads its glTF scene): a 2 x 2 table
    of the file's byte count, or of zero without one."""
    from dataclasses import dataclass
    from pathlib import Path

    import numpy as np

    from bake.products import BaseProduct, setting


    class ToyFiles(BaseProduct):
        name = "toyfiles"
        rank = 51
        output_schema = {"type": "string", "pattern": "\\\\.json$"}

        @dataclass
        class Settings:
            scene: str = setting(type="string", help="A file the product reads.")

        def files(self, p, cfg):
            from bake.pipeline.config import source_path

            return [source_path(cfg, p["scene"])] if p.get("scene") else []

        def build(self, s, env):
            n = len(Path(s["files"][0]).read_bytes()) if s.get("files") else 0  # files(), resolved
            return {"table": np.full((2, 2), n, np.float32)}, {"bytes": n}, None

        def write(self, out, arrays, meta, ws, source_label=None):
            from bake.writers import tables

            tables.write_json(out, {**meta, "table": arrays["table"]})


    PRODUCT = ToyFiles()
''')


@pytest.fixture
def toyfiles(tmp_path, monkeypatch):
    """bake/products/toyfiles/ as a folder in tmp_path, on the products' search path."""
    folder = tmp_path / "search" / "toyfiles"
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text(TOY_FILES)
    monkeypatch.setattr(bake.products, "__path__", [*bake.products.__path__, str(tmp_path / "search")])
    from bake.pipeline import config

    config.schema.cache_clear()
    yield
    sys.modules.pop("bake.products.toyfiles", None)
    config.schema.cache_clear()


def test_registry_is_every_product_folder():
    found = sorted(p.name for p in (ROOT / "bake" / "products").iterdir() if (p / "__init__.py").exists())
    reg = products.registry()
    assert sorted(reg) == found
    assert list(reg) == ["convert", "specular", "irradiance", "dfg", "ltc", "lightmap", "lookup", "probes",
                         "reflection_probes"]  # by rank: schema and report order
    for p in reg.values():
        assert isinstance(p, products.Product), p


def test_defaults_are_the_settings_dataclasses():
    from bake.pipeline import config

    assert config.DEFAULTS["specular"] == {"layout": "cube", "lobe": "ggx", "regions": "level", "min_size": 1, "mapping": "linear",
                                           "first_mip": 0, "overrange": "error"}
    assert config.DEFAULTS["dfg"] == {"size": 128, "kind": "all"}
    assert config.ENV_PRODUCTS == ("convert", "specular", "irradiance", "lightmap", "probes", "reflection_probes")


def test_a_broken_protocol_is_refused(tmp_path, monkeypatch):
    folder = tmp_path / "search" / "half"
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text("PRODUCT = object()\n")
    monkeypatch.setattr(bake.products, "__path__", [*bake.products.__path__, str(tmp_path / "search")])
    try:
        with pytest.raises(Exception, match="does not satisfy bake.products.Product"):
            products.registry()
    finally:
        sys.modules.pop("bake.products.half", None)


def test_nothing_below_the_cli_imports_it():
    code = ("import sys, bake.pipeline.graph, bake.pipeline.config, bake.products\n"
            "for p in bake.products.registry().values(): pass\n"
            "import bake.products.specular.write, bake.writers.brdf_table, bake.products.ltc.write, "
            "bake.products.irradiance.write\n"
            "print(sorted(m for m in sys.modules if m.startswith('bake.cli')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def test_a_toy_product_is_one_folder(toy, tmp_path):
    from bake.pipeline import config, graph, scheduler, schema

    before = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, cwd=ROOT).stdout
    assert "toy" in products.registry()
    s = schema.generate()
    assert "toy" in s["$defs"]["product"]["properties"]["type"]["enum"]
    assert s["$defs"]["toy"]["properties"]["size"] == {"type": "integer", "minimum": 1, "maximum": 64,
                                                       "description": "Table width."}
    base = {"sources": {"sky": {"input": "procedural:uniform:size=8"}}}
    where = tmp_path / "c.toml"
    # the schema: a wrong type and an unknown key
    with pytest.raises(ConfigError, match=r"products\.t\.size: \"x\" is a str"):
        config.from_dict({**base, "products": {"t": {"type": "toy", "size": "x", "output": "t.json"}}}, where)
    with pytest.raises(ConfigError, match=r"products\.t\.sizee: unknown key"):
        config.from_dict({**base, "products": {"t": {"type": "toy", "sizee": 2, "output": "t.json"}}}, where)
    # its own check, and its defaults
    with pytest.raises(ConfigError, match=r"products\.t\.value: 9 is larger than the size"):
        config.from_dict({**base, "products": {"t": {"type": "toy", "size": 2, "value": 9, "output": "t.json"}}}, where)
    cfg = config.from_dict({**base, "products": {"t": {"type": "toy", "output": "t.json"}}}, where,
                           output_dir=tmp_path / "out")
    assert cfg.products["t"] == {"type": "toy", "size": 4, "value": 0.5, "output": "t.json"}
    # bake run: computed, cached, written
    res = scheduler.run(cfg, cache=graph.Cache(tmp_path / "cache"))
    doc = json.loads((tmp_path / "out" / "t.json").read_text())
    assert doc["size"] == 4 and doc["table_shape"] == [4, 4] and doc["table"] == [0.5] * 16, (res, doc)
    after = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, cwd=ROOT).stdout
    assert after == before  # no shared file was touched to add it


def test_an_unimportable_product_folder_is_named(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "bake.products.ltc", None)
    assert "ltc" not in products.registry() and "ltc" in products.unavailable()


def test_code_roots_come_from_the_products(toy):
    """A product's key hashes the import closure of its own `code_roots` (bake.pipeline.keys reads
    them through the registry): its package by default, more where a product declares them."""
    from bake import codeversion
    from bake.pipeline import keys

    reg = products.registry()
    assert reg["toy"].code_roots == ("bake.products.toy",)  # BaseProduct: the package that defines it
    assert reg["dfg"].code_roots == ("bake.products.dfg",)  # defined in bake/products/dfg/product.py
    assert "bake.products.irradiance" in reg["specular"].code_roots
    assert keys.code_roots("dfg") == ("bake.products.dfg", "bake.products.dfg.product")  # + the module the registry loads
    closure = codeversion.closure(keys.code_roots("toy"), own=(keys.GRAPH,)).modules
    assert "bake.products.toy" in closure and "bake.products.dfg" not in closure


def test_a_file_a_product_reads_keys_that_product_only(toyfiles, tmp_path):
    """Product.files: editing a file one product reads re-keys that product (and its write node)
    and no other node; a run recomputes just those; a file it cannot read is one InputError."""
    from bake.errors import InputError
    from bake.pipeline import config, graph, scheduler

    (tmp_path / "a.bin").write_bytes(b"abc")
    (tmp_path / "b.bin").write_bytes(b"abcd")
    data = {"sources": {"sky": {"input": "procedural:uniform:size=8"}},
            "products": {"ta": {"type": "toyfiles", "scene": "a.bin", "output": "ta.json"},
                         "tb": {"type": "toyfiles", "scene": "b.bin", "output": "tb.json"},
                         "tn": {"type": "toyfiles", "output": "tn.json"},
                         "dfg": {"type": "dfg", "size": 4, "samples": 12, "output": "dfg.json"}}}

    def keys():
        cfg = config.from_dict(data, tmp_path / "c.toml", output_dir=tmp_path / "out")
        return cfg, {name: n.key for name, n in graph.build(cfg).items()}

    cfg, k0 = keys()
    scheduler.run(cfg, cache=tmp_path / "cache")
    assert json.loads((tmp_path / "out" / "ta.json").read_text())["bytes"] == 3
    (tmp_path / "a.bin").write_bytes(b"abC")  # the same size, other bytes
    cfg, k1 = keys()
    assert {n for n in k0 if k0[n] != k1[n]} == {"ta", "write:ta"}
    (tmp_path / "b.bin").write_bytes(b"abcde")
    cfg, k2 = keys()
    assert {n for n in k1 if k1[n] != k2[n]} == {"tb", "write:tb"}
    res = scheduler.run(cfg, cache=tmp_path / "cache")
    assert sorted(res.computed) == ["ta", "tb", "write:ta", "write:tb"], res.computed
    assert json.loads((tmp_path / "out" / "tb.json").read_text())["bytes"] == 5
    (tmp_path / "a.bin").write_bytes(b"abc")  # the first bytes again: the first key again
    assert keys()[1]["ta"] == k0["ta"]
    (tmp_path / "a.bin").unlink()
    with pytest.raises(InputError, match=r"a\.bin: cannot read it: .*products\.ta reads it"):
        keys()


def test_a_settings_field_named_files_is_refused(tmp_path, monkeypatch):
    """build() gets the product's extra input files as s["files"]: no setting may take that name."""
    folder = tmp_path / "search" / "clash"
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text(TOY.replace("value: float = setting(0.5,", "files: float = setting(0.5,")
                                        .replace('name = "toy"', 'name = "clash"'))
    monkeypatch.setattr(bake.products, "__path__", [*bake.products.__path__, str(tmp_path / "search")])
    try:
        with pytest.raises(Exception, match=r"Settings has a field `files`"):
            products.registry()
    finally:
        sys.modules.pop("bake.products.clash", None)
