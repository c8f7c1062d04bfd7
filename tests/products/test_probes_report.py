"""The probes section of `bake report` (bake/analysis/report/probes.py): its brute-force reference
against a closed form, and one scene's sweep through the whole bake at a tiny size."""

import math

import numpy as np

from bake.analysis.report import probes as R
from bake.scene import generate
from bake.scene.rays import Tracer


def test_reference_matches_the_open_plane_closed_form():
    """Above an (effectively infinite) plane under a uniform sky, E(n) = pi L (1 + n_y) / 2; the sun
    term is exact: E_sun max(n . l, 0) where nothing blocks it."""
    p, f, _ = generate.quad_grid([-500, 0, -500], [0, 0, 1000], [1000, 0, 0])
    tr = Tracer(p, f)
    rng = np.random.default_rng(0)
    x = rng.uniform([-1, 0.1, -1], [1, 2, 1], (60, 3))
    n = rng.normal(size=(60, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    l = np.array([0.0, 0.6, 0.8])
    E, se, sunlit = R.reference_irradiance(tr, x, n, 2.0, (10.0, l), samples=4096)
    want = math.pi * 2.0 * (1 + n[:, 1]) / 2 + 10.0 * np.maximum(n @ l, 0.0)
    # 5 standard errors of the Monte Carlo part (its own, i.i.d.) + the 0.1 % of sky the plane's
    # 500 m edge lets in below the horizon at 2 m height
    assert (np.abs(E - want) <= 5 * se + 2e-3 * want.max()).all()
    assert sunlit.tolist() == (n @ l > 0).tolist()


def test_one_scene_sweep_at_a_tiny_size(tmp_path, monkeypatch):
    monkeypatch.setitem(R.RAYS, "small", [16, 64])
    monkeypatch.setitem(R.POINTS, "small", 60)
    monkeypatch.setitem(R.REFERENCE_SAMPLES, "small", 256)
    rec = R.sweep_scene("plane", "small", tmp_path)
    rows = rec["settings"]
    assert [r["params"]["rays"] for r in rows] == [16, 64]
    for r in rows:
        assert 0 < r["error"]["value"] < 0.2 and r["memory_bytes"] > 0 and r["seconds"] > 0
        assert r["states"]["invalid"] == 0
    assert rows[1]["error"]["sh_se"] < rows[0]["error"]["sh_se"]  # more rays, smaller estimate
    assert "closed form" in rec["reference"] and rec["reference_check"] < 0.1
