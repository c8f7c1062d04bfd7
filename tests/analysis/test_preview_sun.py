"""bake preview --sun extract and the preview's supersampled normals (bake/analysis/preview.py).

Twin (float64 numpy, from the maths): the GGX lobe of a uniform distant disk integrated by a
Fibonacci quadrature of the cap, f = D G2 F / (4 n.v n.l) (Walter et al. 2007, height-correlated
Smith, Schlick), against the representative point the split-sum side uses.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from bake import ingest
from bake.analysis import preview

SMALL = dict(size=16, columns=4, samples=64, spec_size=32)


def ggx_disk_reference(n, d, sigma, roughness, f0, count=40000):
    """(1 / L) int_disk f(v, l) (n.l)+ dl for v = +Z, by a Fibonacci lattice on the cap around d."""
    a = roughness ** 2
    k = np.arange(count) + 0.5
    ct = 1.0 - (1.0 - math.cos(sigma)) * k / count
    ph = k * math.pi * (3.0 - math.sqrt(5.0))
    st = np.sqrt(1.0 - ct * ct)
    t = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    t /= np.linalg.norm(t)
    b = np.cross(d, t)
    l = (st * np.cos(ph))[:, None] * t + (st * np.sin(ph))[:, None] * b + ct[:, None] * d
    v = np.array([0.0, 0.0, 1.0])
    nl, nv = l @ n, float(n @ v)
    h = l + v
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    nh, vh = h @ n, h @ v
    D = a * a / (math.pi * (nh * nh * (a * a - 1.0) + 1.0) ** 2)
    lam = lambda c: 0.5 * (-1.0 + np.sqrt(1.0 + a * a * (1.0 - c * c) / (c * c)))  # noqa: E731
    G2 = 1.0 / (1.0 + lam(nv) + lam(np.maximum(nl, 1e-9)))
    F = np.asarray(f0)[None, :] + (1.0 - np.asarray(f0)[None, :]) * (1.0 - vh[:, None]) ** 5
    f = (D * G2 / (4.0 * nv * np.maximum(nl, 1e-9)))[:, None] * F
    omega = 2.0 * math.pi * (1.0 - math.cos(sigma))
    return (f * np.maximum(nl, 0.0)[:, None]).mean(axis=0) * omega


@pytest.mark.parametrize("roughness", [0.3, 0.6, 1.0])
def test_representative_point_against_the_disk_integral(roughness):
    """Near the mirror direction the shortcut should hold; Karis's normalisation is approximate:
    the area-light study (docs/arealights.md) measures 15-20 % median over all views, so 25 %."""
    sigma = math.radians(0.5)
    n = np.array([0.2, 0.1, 1.0])
    n /= np.linalg.norm(n)
    R = 2.0 * n[2] * n - np.array([0.0, 0.0, 1.0])
    d = R + np.array([0.0, 0.02, 0.0])
    d /= np.linalg.norm(d)
    light = {"direction": d, "angular_radius": sigma, "radiance": np.ones(3)}
    f0 = np.array([1.0, 0.766, 0.336])
    got = preview.shade_sun(light, n[None], roughness, f0, np.zeros(3))[0]
    want = ggx_disk_reference(n, d, sigma, roughness, f0)
    assert np.all(np.abs(got / want - 1.0) < 0.25), (got, want)


def test_mirror_sees_the_disk_where_R_falls_inside():
    n = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, math.sqrt(1 - 0.09)]])
    light = {"direction": np.array([0.0, 0.0, 1.0]), "angular_radius": math.radians(1.0), "radiance": np.full(3, 7.0)}
    out = preview.shade_sun(light, n, 0.0, np.full(3, 0.5), np.zeros(3))
    assert np.allclose(out[0], 0.5 * 7.0) and np.allclose(out[1], 0.0)


def test_subgrid_of_one_is_the_grid():
    ns, valid, mask, col, row = preview.sphere_subgrid(12, 3, supersample=1)
    n0, mask0, _, _ = preview.sphere_grid(12, 3)
    assert np.array_equal(ns[..., 0, :], n0) and np.array_equal(valid[..., 0], mask0)
    ns, valid, mask, _, _ = preview.sphere_subgrid(12, 3, supersample=3)
    assert valid[mask].any(axis=-1).all() and not valid[~mask].any()
    assert np.allclose(np.linalg.norm(ns[valid], axis=-1), 1.0)


@pytest.fixture(scope="module")
def sky():
    env = ingest.load("procedural:sky:size=512")
    keep = preview.render(env, supersample=2, **SMALL)
    extract = preview.render(env, supersample=2, sun="extract", **SMALL)
    return keep, extract


@pytest.mark.slow  # end to end (renders)
def test_extracted_sun_lowers_the_metal_error(sky):
    """The issue's target, at test size (16 px, 64 spp): >= 3x lower mean metal error (measured at
    128 px in docs/sun.md: 9x on procedural:sky)."""
    keep, extract = sky
    assert len(extract["products"]["lights"]) == 1
    assert keep["errors"][0].mean() >= 3.0 * extract["errors"][0].mean(), (keep["errors"][0], extract["errors"][0])
    st = extract["settings"]
    assert st["sun"] == "extract" and "representative_point" in st["sun_shading"]["specular"]
    # the brute force is the same rendering of the original environment in both
    assert np.array_equal(keep["brute"], extract["brute"])


@pytest.mark.slow  # end to end (renders)
def test_without_a_sun_extract_changes_nothing():
    env = ingest.load("procedural:sky:size=128:sun=0")
    a = preview.render(env, supersample=1, **SMALL)
    b = preview.render(env, supersample=1, sun="extract", **SMALL)
    assert b["products"]["lights"] == []
    assert np.array_equal(a["split"], b["split"]) and np.array_equal(a["errors"], b["errors"])


def test_unknown_modes_are_config_errors():
    from bake.errors import ConfigError

    env = ingest.load("procedural:uniform:size=16")
    for kw in ({"sun": "remove"}, {"lookup": "bent"}, {"supersample": 0}):
        with pytest.raises(ConfigError):
            preview.render(env, **SMALL, **kw)


@pytest.mark.slow  # end to end (renders)
def test_cli_sun_extract(tmp_path):
    out = tmp_path / "p.png"
    proc = subprocess.run([sys.executable, "-m", "bake", "preview", "procedural:sky:size=512", str(out), "--size", "8",
                           "--columns", "3", "--samples", "16", "--spec-size", "16", "--sun", "extract", "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["settings"]["sun"] == "extract" and len(doc["settings"]["lights"]) == 1
    assert doc["settings"]["supersample"] == preview.SUPERSAMPLE and out.exists()
    bad = subprocess.run([sys.executable, "-m", "bake", "preview", "procedural:sky:size=64", str(tmp_path / "q.png"),
                          "--sun", "remove"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("error: ") and not (tmp_path / "q.png").exists()
