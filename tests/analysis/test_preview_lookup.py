"""`bake preview --lookup fitted` (bake.analysis.preview.specular_lookup): the preview reads the
chain through bake.products.lookup's table. The fit itself is tested in
tests/products/test_lookup.py; here the wiring, with tables whose effect is known exactly:
a zero table is the plain read, and a table bending fully to n (t = 1) with no lod offset reads
the chain along n itself."""

import numpy as np
import pytest

from bake import ingest
from bake.analysis import preview
from bake.products import lookup, specular


@pytest.fixture(scope="module")
def chain():
    return specular.prefilter(ingest.load("procedural:sky:size=64"), 16, quality="draft")


def normals(k=200, seed=1):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(k, 3))
    n[:, 2] = np.abs(n[:, 2]) + 0.05  # facing the +Z view
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_zero_table_is_the_plain_read(chain, monkeypatch):
    table = np.zeros((8, 8, 2))
    monkeypatch.setattr(lookup, "cached_table", lambda *a, **k: table)
    n = normals()
    nov = n[:, 2]
    R = 2.0 * nov[:, None] * n - np.array([0.0, 0.0, 1.0])
    for r in (0.0, 0.3, 0.8):
        plain = preview.specular_lookup(chain, R, n, nov, r, "plain")
        fitted = preview.specular_lookup(chain, R, n, nov, r, "fitted")
        # the same directions and lods through two code paths: float64 rounding apart
        np.testing.assert_allclose(fitted, plain, rtol=1e-6, atol=1e-9)


def test_full_bend_reads_along_the_normal(chain, monkeypatch):
    table = np.zeros((8, 8, 2))
    table[..., 0] = 1.0  # t = 1: normalize(mix(R, n, 1)) = n
    monkeypatch.setattr(lookup, "cached_table", lambda *a, **k: table)
    n = normals()
    nov = n[:, 2]
    R = 2.0 * nov[:, None] * n - np.array([0.0, 0.0, 1.0])
    got = preview.specular_lookup(chain, R, n, nov, 0.5, "fitted")
    np.testing.assert_allclose(got, preview.read_chain(chain, n, 0.5), rtol=1e-6, atol=1e-9)
    assert not np.allclose(got, preview.read_chain(chain, R, 0.5), rtol=1e-3)  # the bend moved the read


def test_unknown_lookup_is_refused(chain):
    from bake.errors import ConfigError

    n = normals(4)
    with pytest.raises(ConfigError, match="unknown lookup"):
        preview.specular_lookup(chain, n, n, n[:, 2], 0.5, "nearest")
