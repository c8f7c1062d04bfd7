"""Numbers and conventions the documentation states, measured with bake's own code, so a user's
first guess (the doc) stays right: the cross frame of R&H's published SH (docs/irradiance.md), the
DFG table's quadrature (`bake dfg --help`, docs/brdf-tables.md), the LTC magnitude / Fresnel
error (docs/ltc.md, README.md), and the over-range error's wording (docs/writers.md)."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import shared
from tests.products.test_sh import EUCALYPTUS, GRACE_RH

pytestmark = pytest.mark.slow  # end to end, several seconds each: `make test-fast` leaves it out

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SH_NAMES = ["L00", "L1-1", "L10", "L11", "L2-2", "L2-1", "L20", "L21", "L22"]


def run_bake(capsys, argv):
    from bake.cli import main

    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return e.value.code, out, err


# ------------------------------------------------------------------- docs/irradiance.md: frames
# (cross, published table, scale as in tests/products/test_sh.py, the doc's stated worst error in rh / yup)
CROSSES = [("cross/grace_cross.hdr", GRACE_RH, 127.96 / 10, 0.0050, 1.42),
           ("cross/rnl_cross.hdr", EUCALYPTUS, 9.99, 0.0031, 0.26)]


@pytest.mark.data
@pytest.mark.parametrize("name,table,scale,rh_err,yup_err", CROSSES, ids=[c[0] for c in CROSSES])
def test_crosses_match_published_sh_in_frame_rh(capsys, tmp_path, monkeypatch, name, table, scale, rh_err, yup_err):
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path / "cache"))
    src = shared(name)
    doc = (DOCS / "irradiance.md").read_text()
    assert "match **`--frame rh`** for crosses" in doc
    got = {}
    for frame in ("rh", "yup"):
        out = tmp_path / f"{frame}.json"
        code, _, err = run_bake(capsys, ["irradiance", src, out, "--frame", frame])
        assert code == 0, err
        got[frame] = np.array(json.loads(out.read_text())["bases"]["sh2"]["radiance"]).reshape(9, 3) / scale
    l00 = np.abs(table[0]).max()
    err_rh = np.abs(got["rh"] - table).max() / l00
    err_yup = np.abs(got["yup"] - table).max() / l00
    # the doc's figures (2 digits) with a 0.05 %-of-|L00| margin for the projection's rounding
    assert err_rh <= rh_err + 5e-4, f"{name}: --frame rh is {err_rh:.2%} of |L00| from the published table"
    assert abs(err_yup - yup_err) <= 0.01, f"{name}: --frame yup is {err_yup:.2%} of |L00| off"
    big = np.abs(table).max(axis=1) > 0.02 * l00
    flips = [SH_NAMES[i] for i in range(9) if big[i] and np.all(np.sign(got["yup"][i]) != np.sign(table[i]))]
    assert flips == ["L10", "L2-1", "L21"], flips  # what the doc says yup does
    assert not any(big[i] and np.any(np.sign(got["rh"][i]) != np.sign(table[i])) for i in range(9))


# ------------------------------------------------------------------- bake dfg: the quadrature
def test_dfg_samples_are_gauss_legendre_evaluations(capsys):
    from bake.products import dfg

    code, out, _ = run_bake(capsys, ["dfg", "--help"])
    assert code == 0
    help_text = " ".join(out.split())
    samples = help_text[help_text.index("--samples"):help_text.index("--kind")]
    assert "Gauss-Legendre" in samples and "Hammersley points per texel" not in samples, samples
    _, meta = dfg.build(size=2, samples=12, kind="single")
    assert "Gauss-Legendre" in meta["quadrature"]
    assert "Gauss-Legendre" in (DOCS / "brdf-tables.md").read_text()


# ------------------------------------------------------------------- docs/ltc.md: E / F error
def _doc_ltc_errors():
    text = " ".join((DOCS / "ltc.md").read_text().split())
    m = re.search(r"max \|error\| ([0-9.]+e-\d+) / ([0-9.]+e-\d+) over rows 0 - 63", text)
    assert m, "docs/ltc.md no longer states the E / F error"
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"Magnitude and Fresnel within {m.group(1)} / {m.group(2)}" in readme
    return float(m.group(1)), float(m.group(2))


def test_ltc_magnitude_fresnel_error_is_the_documented_one():
    """The documented worst errors are those measured at the worst cells (found over the full
    64 x 64 table, 7 min; here only rows 56-63 and the columns that matter) against a converged
    reference. Tolerance: the doc gives 2 digits, so +-5 %."""
    from reference.brdf_ref import dfg_reference

    from bake.products import ltc

    doc_e, doc_f = _doc_ltc_errors()
    r, alpha, cos_v = ltc.axes(64)
    rows = np.arange(56, 64)
    cols = np.array([0, 3, 5, 8, 20, 49, 63])
    E, F = ltc.albedo_values(alpha[cols], cos_v[rows])
    E, F = E.astype(np.float32), F.astype(np.float32)  # what ltc_2 stores
    A, B, _ = dfg_reference(cos_v[rows][None, :], np.sqrt(alpha[cols])[:, None], n_u=96, n_phi=48)
    e_max = np.abs(E - (A + B)).max()
    f_max = np.abs(F - B).max()
    assert abs(e_max - doc_e) <= 0.05 * doc_e, f"E: measured {e_max:.3g}, documented {doc_e:g}"
    assert abs(f_max - doc_f) <= 0.05 * doc_f, f"F: measured {f_max:.3g}, documented {doc_f:g}"


# ------------------------------------------------------------------- docs/writers.md: the error
def test_overrange_error_in_the_docs_is_the_real_one(tmp_path):
    from bake.envmap import EnvMap
    from bake.errors import FormatError
    from bake.writers.envmap import write_envmap

    data = np.full((1, 4, 8, 3), 0.5, np.float32)
    data[0, 0, :5] = 1e6  # 15 values, as in the example
    out = tmp_path / "sky.exr"
    with pytest.raises(FormatError) as e:
        write_envmap(out, EnvMap("latlong", data))
    text = " ".join((DOCS / "writers.md").read_text().split())
    shown = str(e.value).replace(str(out), "sky.exr")
    assert f"error: {shown}" in text, shown
