"""Per-region sample counts under --max-error (bake/products/specular/regions.py, `regions="face"`;
kernels/prefilter.py's Regions): the allocation against its closed form and a brute-force twin,
the region parts against the level-wide estimate, the kernel's per-region runs against
single-count runs, determinism, and the option's plumbing."""

import numpy as np
import pytest

from bake.errors import ConfigError
from bake.products import specular as S
from bake.products.specular import regions as R
from tests.products.test_specular import sky_sun

# Tolerances
# allocate() bisects lambda to 1e-12 relative and each root to ~1e-13: its real-valued counts
# match the closed form to well under one part in 1e6 before the ceiling.
ALLOC_RTOL = 1e-6
# region_parts' shares are float64 sums of the same terms replica_noise / blur_bias sum.
SHARE_RTOL = 1e-9


def neyman_twin(A, T, target):
    """The textbook Neyman allocation without the blur term: n_k = sqrt(A_k / T_k) sum_j
    sqrt(A_j T_j) / E^2 (Cochran 1977, eq. 5.26 with cost T_k per unit of n_k)."""
    A, T = np.asarray(A, np.float64), np.asarray(T, np.float64)
    return np.sqrt(A / T) * np.sum(np.sqrt(A * T)) / target ** 2


def test_allocation_is_neyman_without_blur():
    A = np.array([4e-4, 1e-4, 9e-4, 1e-6, 2.5e-5, 1e-4])  # e_noise^2 x count, per face
    T = np.array([1024, 1024, 1024, 1024, 1024, 2048], np.float64)
    target = 0.002
    want = neyman_twin(A, T, target)
    got = R._roots(T, A, np.zeros(6), 1.0)  # n(lambda) ~ sqrt(A / T): the shape
    np.testing.assert_allclose(got / got.sum(), want / want.sum(), rtol=ALLOC_RTOL)
    n = R.allocate(np.ones(6), A, np.zeros(6), T, target, lo=1, hi=10 ** 9)
    np.testing.assert_array_equal(n, np.ceil(want * (1 - ALLOC_RTOL)).astype(np.int64))
    assert np.sum(A / n) <= target ** 2  # the target is met


def test_allocation_minimises_cost_brute_force():
    """With the blur term: no other integer allocation on a grid around allocate()'s meets the
    target for fewer samples (a brute-force twin over 3 regions)."""
    A = np.array([2e-3, 5e-4, 1e-4])
    B = np.array([4e-2, 1e-3, 5e-2])
    T = np.array([300.0, 500.0, 200.0])
    target = 0.004
    n = R.allocate(np.ones(3), A, B, T, target, lo=1, hi=10 ** 6)
    err = lambda m: np.sum(A / m + B / m ** 2)  # noqa: E731
    assert err(n.astype(np.float64)) <= target ** 2
    best = np.inf
    grid = [np.unique(np.round(np.geomspace(max(1, x / 2), 2 * x, 60))) for x in n]
    for a in grid[0]:
        for b in grid[1]:
            # the cheapest c meeting the target for this (a, b): solve the quadratic in 1 / c
            rest = target ** 2 - A[0] / a - B[0] / a ** 2 - A[1] / b - B[1] / b ** 2
            if rest <= 0:
                continue
            inv = (-A[2] + np.sqrt(A[2] ** 2 + 4 * B[2] * rest)) / (2 * B[2])
            best = min(best, T[0] * a + T[1] * b + T[2] * np.ceil(1.0 / inv))
    cost = float(np.sum(T * n))
    assert cost <= best * 1.01, f"allocate {n}: {cost:.0f} samples, brute force {best:.0f}"


def test_allocation_bounds_and_unreachable():
    A, B, T = np.array([1e-2, 1e-8]), np.zeros(2), np.array([10.0, 10.0])
    n = R.allocate(np.ones(2), A, B, T, 1e-3, lo=8, hi=100)
    assert list(n) == [100, 100]  # cannot reach: the cap everywhere
    n = R.allocate(np.ones(2), np.array([1e-8, 0.0]), B, T, 0.1, lo=8, hi=100)
    assert list(n) == [8, 8]  # already there: the floor everywhere


def test_region_grid_and_index_match_the_kernels_rule():
    assert R.region_grid("cube", 32, 32) == (R.NO_SPLIT, 1, 1, 6)
    shift, cols, rows, n = R.region_grid("octahedral", 64, 64)
    assert (1 << shift, cols, rows, n) == (16, 4, 4, 16)
    idx = np.arange(64 * 64)
    reg = R.region_of(idx, 64, 64, (shift, cols, rows, n))
    y, x = idx // 64, idx % 64
    np.testing.assert_array_equal(reg, (y // 16) * 4 + x // 16)
    assert np.all(R.region_texels(64, 64, 1, (shift, cols, rows, n)) == 256)


def _with_counts(monkeypatch, counts):
    """prefilter with its second run's counts for the split levels forced to `counts[level]`."""
    real = S.allocate

    def forced(current, noise2, blur2, texels, target, lo, hi, margin=1.0):
        real(current, noise2, blur2, texels, target, lo, hi, margin)
        return np.asarray(forced.next.pop(0), np.int64)

    forced.next = list(counts)
    monkeypatch.setattr(S, "allocate", forced)


def test_kernel_reads_each_regions_own_run(monkeypatch):
    """A texel of face k with region counts n gets the value of a single-count run at n_k: the
    per-region tables and the kernel's region lookup change which samples a texel reads and
    nothing else. (Level 1 of a 16 chain: 8x8 faces, split by faces.)"""
    src = sky_sun(32, sun=1.0e3)
    per_face = [16, 24, 40, 16, 64, 24]
    monkeypatch.setattr(S, "MAX_ERROR_RERUNS", 1)
    monkeypatch.setattr(R, "REGION_MIN_REPLICA", 1)
    _with_counts(monkeypatch, [per_face])
    split = S.prefilter(src, 16, max_error=1e-4, regions="face", roughness=[0.0, 0.3])
    assert split.region_samples == {1: per_face}
    for n in set(per_face):
        monkeypatch.setattr(S, "level_samples", lambda base, r, lobe="ggx", n=n: n)
        one = S.prefilter(src, 16, samples=1, roughness=[0.0, 0.3])
        for f in np.flatnonzero(np.array(per_face) == n):
            np.testing.assert_array_equal(split.levels[1].data[f], one.levels[1].data[f], err_msg=f"face {f} at {n}")


def test_region_parts_add_up_to_the_level_estimate():
    rng = np.random.default_rng(3)
    h = w = 16
    data = np.abs(rng.normal(1.0, 0.3, (6, h, w, 3)))
    from bake.envmap import EnvMap

    omega = EnvMap("cube", data.astype(np.float32)).solid_angles()
    index = S.replica_texels(6 * h * w)
    rep = data.reshape(-1, 3)[index] + rng.normal(0, 0.01, (len(index), 3)) * (1 + np.arange(len(index)) % 6)[:, None]
    probe = data.reshape(-1, 3)[index] + rng.normal(0, 0.02, (len(index), 3))
    grid = R.region_grid("cube", h, w)
    parts = R.region_parts(data, rep, probe, index, omega, grid, h, w)
    for k in ("noise", "blur", "signal"):
        assert abs(parts[k].sum() - 1.0) <= SHARE_RTOL
    # twin: face k's part of the replica term, by masking the other faces' differences
    face = index // (h * w)
    noise = S.replica_noise(data, rep, index, omega) ** 2
    for f in range(6):
        masked = np.where((face == f)[:, None], rep, data.reshape(-1, 3)[index])
        want = S.replica_noise(data, masked, index, omega) ** 2 / noise
        assert abs(parts["noise"][f] - want) <= SHARE_RTOL * max(want, 1e-12), f"face {f}"


def test_regions_reach_the_target_for_fewer_samples():
    """The point of it: a sun on one face, a tight target. Both modes reach it (estimated); the
    per-face counts do it for fewer samples (measured in bench/bench_specular_regions.py:
    1.1-2.7x fewer on the bench panoramas)."""
    src = sky_sun(64, sun=1.0e4)
    target = 0.001
    level = S.prefilter(src, 32, max_error=target)
    face = S.prefilter(src, 32, max_error=target, regions="face")
    assert face.region_samples, "no level was split"

    def total(ch):
        t = 0
        for lev, (x, n) in enumerate(zip(ch.levels, ch.samples)):
            if n > 0:
                cs = (ch.region_samples or {}).get(lev)
                t += x.data[..., 0].size * n if cs is None else int(np.sum(np.asarray(cs) * x.height * x.width))
        return t

    assert max(face.error) <= target * 1.05 and max(level.error) <= target * 1.05
    assert total(face) < total(level), f"face {total(face)} level {total(level)} samples"


def test_regions_bit_identical_for_any_thread_count():
    src = sky_sun(32, sun=1.0e4)
    runs = [S.prefilter(src, 16, max_error=0.001, regions="face", threads=t) for t in (1, 2)]
    for lev, (a, b) in enumerate(zip(runs[0].levels, runs[1].levels)):
        np.testing.assert_array_equal(a.data, b.data, err_msg=f"level {lev}")
    assert runs[0].region_samples == runs[1].region_samples and runs[0].error == runs[1].error


def test_regions_without_max_error_change_nothing():
    """Without --max-error there is no pilot to split from: the chain is the per-level one, bit
    for bit, and records no region counts."""
    src = sky_sun(32, sun=1.0e3)
    a = S.prefilter(src, 16, quality="draft")
    b = S.prefilter(src, 16, quality="draft", regions="face")
    for x, y in zip(a.levels, b.levels):
        np.testing.assert_array_equal(x.data, y.data)
    assert b.region_samples is None and "region_samples" not in b.meta()


def test_octahedral_regions_run():
    src = sky_sun(64, sun=1.0e4, layout="octahedral")
    ch = S.prefilter(src, 32, layout="octahedral", max_error=0.001, regions="face")
    for lev, counts in (ch.region_samples or {}).items():
        assert len(counts) == R.region_grid("octahedral", ch.levels[lev].height, ch.levels[lev].width)[3]
    assert all(np.isfinite(x.data).all() for x in ch.levels)


def test_bad_regions_is_refused():
    with pytest.raises(ConfigError, match="regions"):
        S.prefilter(sky_sun(8), 4, regions="tile")


def test_cli_regions_option(tmp_path):
    from click.testing import CliRunner

    from bake import cli

    out = tmp_path / "c.exr"
    r = CliRunner().invoke(cli.cli, ["specular", "procedural:sky:size=32", str(out), "--size", "16", "--max-error", "0.002",
                                  "--regions", "face", "--json"])
    assert r.exit_code == 0, r.output
    assert '"region_samples"' in r.output
    r = CliRunner().invoke(cli.cli, ["specular", "procedural:sky:size=32", str(out), "--size", "16", "--regions", "tiles"])
    assert r.exit_code != 0 and "Traceback" not in r.output
