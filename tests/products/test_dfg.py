"""DFG split-sum tables: warp kernel vs the float64 quadrature twin, limits, and the CLI."""

import numpy as np
import pytest

from bake.products import dfg
from tests.reference.brdf_ref import dfg_bruteforce, dfg_reference

# texel centres of the default 128 table: both edges, grazing rows, and a spread in between
N = dfg.DEFAULT_SIZE
IDX = np.array([0, 1, 2, 5, 9, 16, 33, 50, 64, 80, 101, 127])
NODES = dfg.texel_centres(N)[IDX]


@pytest.fixture(scope="module")
def reference():
    # Graded Gauss-Legendre, converged to < 1e-8 at these orders (test_reference_converged)
    return dfg_reference(NODES[None, :], NODES[:, None])


@pytest.mark.slow
def test_reference_converged():
    a = np.array(dfg_reference(NODES[None, ::3], NODES[::3, None]))
    b = np.array(dfg_reference(NODES[None, ::3], NODES[::3, None], n_u=40, n_phi=28))
    err = np.abs(a - b).max(axis=(1, 2))
    # the reference must be at least 10x tighter than the 1e-4 it is used to check (measured 2e-6)
    assert err.max() < 1e-5, err


def test_reference_matches_bruteforce():
    # independent midpoint rule over l (no importance mapping): only moderate roughness, where the
    # 400 x 800 grid resolves the lobe; 2e-4 is that rule's own error at this resolution
    for nov, r in [(0.5, 0.7), (0.9, 0.5), (0.2, 0.9)]:
        A, B, _ = dfg_reference(nov, r)
        a, b = dfg_bruteforce(nov, r, 400)
        assert abs(A - a) < 2e-4 and abs(B - b) < 2e-4, (nov, r, A, a, B, b)


@pytest.mark.slow
def test_ggx_matches_reference_at_default_samples(reference):
    A, B, _ = dfg.dfg_values(NODES, NODES, dfg.DEFAULT_SAMPLES, cloth=False)
    for name, got, want in [("A", A, reference[0]), ("B", B, reference[1])]:
        err = np.abs(got - want)
        j, i = np.unravel_index(err.argmax(), err.shape)
        # the bar: max |error| <= 1e-4 at the default settings
        assert err.max() <= 1e-4, f"{name}: {err.max():.3g} at roughness {NODES[j]:.4f}, n.v {NODES[i]:.4f}"


@pytest.mark.slow  # the full 64x64 fit / float64 reference fixture
def test_cloth_matches_reference(reference):
    _, _, C = dfg.dfg_values(NODES, NODES, dfg.DEFAULT_SAMPLES, ggx=False)
    want = reference[2]
    rel = np.abs(C - want) / np.maximum(want, 1.0)
    j, i = np.unravel_index(rel.argmax(), rel.shape)
    # C reaches ~20 at grazing, low roughness (Neubelt V is not energy conserving): error relative
    # to max(C, 1), i.e. absolute where C <= 1
    assert rel.max() <= 1e-3, f"C: {rel.max():.3g} at roughness {NODES[j]:.4f}, n.v {NODES[i]:.4f}"


def test_limits_finite_and_energy():
    nov = np.array([0.0, 1e-2, 0.5, 1.0])
    r = np.array([0.0, 1e-4, 0.5, 1.0])
    A, B, C = dfg.dfg_values(nov, r, 1024)
    assert np.isfinite(A).all() and np.isfinite(B).all() and np.isfinite(C).all()
    # A + B <= 1: the GGX lobe never creates energy; 2e-5 = float32 sum rounding + QMC error at 1024
    assert (A + B).max() <= 1.0 + 2e-5, (A + B).max()
    # roughness -> 0: mirror, A + B -> 1 and B -> (1 - n.v)^5 for n.v >> alpha (at n.v ~ alpha the
    # Smith shadowing of even the smoothest surface is real: n.v = 1e-6 at alpha = 1e-6 gives 0.89)
    assert np.abs(A[:2] + B[:2] - 1.0).max() < 1e-4, A[:2] + B[:2]
    assert np.abs(B[0] - (1.0 - nov) ** 5).max() < 1e-4, (B[0], (1.0 - nov) ** 5)


def test_energy_below_one_over_table():
    table, meta = dfg.build(size=32, samples=1024, kind="single")
    s = table[..., 0] + table[..., 1]
    assert s.max() <= 1.0 + 2e-5, s.max()  # same reason as above
    assert meta["channels"] == ["A", "B"]


def test_kinds_are_consistent():
    single, _ = dfg.build(size=8, samples=256, kind="single")
    multi, _ = dfg.build(size=8, samples=256, kind="multiscatter")
    both, _ = dfg.build(size=8, samples=256, kind="all")
    cloth, _ = dfg.build(size=8, samples=256, kind="cloth")
    np.testing.assert_array_equal(multi[..., 0], single[..., 1])
    np.testing.assert_allclose(multi[..., 1], single[..., 0] + single[..., 1], rtol=0, atol=1e-7)
    np.testing.assert_array_equal(both[..., :2], multi)
    np.testing.assert_array_equal(both[..., 2], cloth[..., 0])


def test_thread_count_does_not_change_bits(monkeypatch):
    monkeypatch.setenv("BAKE_THREADS", "1")
    one, _ = dfg.build(size=8, samples=256, kind="all")
    monkeypatch.setenv("BAKE_THREADS", "2")
    two, _ = dfg.build(size=8, samples=256, kind="all")
    np.testing.assert_array_equal(one, two)


def test_bad_settings_raise():
    from bake.errors import ConfigError

    with pytest.raises(ConfigError, match="--kind"):
        dfg.build(size=8, samples=64, kind="sheen")
    with pytest.raises(ConfigError, match="--size"):
        dfg.build(size=1, samples=64, kind="single")


def test_cli_writes_every_format(tmp_path):
    import json

    import OpenImageIO as oiio
    from click.testing import CliRunner

    from bake.cli.commands.dfg import command

    runner = CliRunner()
    for name, kind in [("t.exr", "all"), ("t.png", "single"), ("t.json", "multiscatter"), ("t.h", "cloth")]:
        res = runner.invoke(command, [str(tmp_path / name), "--size", "8", "--samples", "64", "--kind", kind])
        assert res.exit_code == 0, res.output
    img = oiio.ImageBuf(str(tmp_path / "t.exr"))
    assert (img.spec().width, img.spec().height, img.spec().nchannels) == (8, 8, 3)
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["table_shape"] == [8, 8, 2] and data["channels"] == ["B", "A+B"]
    assert "static const float BAKE_DFG_CLOTH_TABLE[8 * 8 * 1]" in (tmp_path / "t.h").read_text()


def test_png_refuses_values_above_one(tmp_path):
    from bake.cli.commands.dfg import write_table
    from bake.errors import FormatError

    table = np.full((4, 4, 1), 1.5, np.float32)
    with pytest.raises(FormatError, match="PNG"):
        write_table(tmp_path / "c.png", table, {"conventions": {}}, "x")
    assert not (tmp_path / "c.png").exists()
