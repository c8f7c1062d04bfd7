"""The report's BC6H section (bake/analysis/report/bc6h.py): its numbers are measured, so test
their properties, not values: a constant environment stays within one half-float step in every profile, a
better profile is never worse than `fast` on the chain, RGBA16F's rounding is below every
profile's error, the BC6H KTX2 is about 1/8 of the RGBA16F one, and a radiance BC6H cannot hold
is stated, not encoded."""

import numpy as np
import pytest

from bake import ingest
from bake.analysis.report import bc6h as R


@pytest.fixture(scope="module")
def section():
    envs = [ingest.load("procedural:sky"), ingest.load("procedural:uniform:value=2")]
    return R.measure(envs, ["sky", "uniform"], "small")


def test_constant_environment_is_exact_in_every_profile(section):
    row = section["rows"][1]
    ulp = np.log2(1.0 + 2.0**-9)  # one half-float step at 2.0 (10 mantissa bits: 2^-9 relative in [2, 4))
    for p in row["profiles"]:
        # a flat block decodes within one half step of its value (the resampled constant is 2.0 to
        # float32 rounding, which BC6H's quantised endpoint may not hold exactly)
        assert p["chain"]["stops"] <= ulp and max(lv["max"] for lv in p["levels"]) <= ulp, p["profile"]


def test_profiles_order_on_the_sky(section):
    row = {p["profile"]: p for p in section["rows"][0]["profiles"]}
    assert row["rgba16f"]["chain"]["stops"] < row["fast"]["chain"]["stops"] / 10  # half rounding ~2e-4 stops, BC6H ~1e-2
    for name in ("basic", "slow", "best"):
        # a slower profile searches more partitions / endpoints: never worse than fast beyond 1 %
        # (the encoders are heuristics; 1 % leaves room for a tie broken differently)
        assert row[name]["chain"]["stops"] <= row["fast"]["chain"]["stops"] * 1.01, name
    assert [lv["size"] for lv in row["fast"]["levels"]] == [32, 16, 8, 4, 2, 1]


def test_bc6h_is_an_eighth_of_half_floats(section):
    b = section["rows"][0]["ktx2_bytes"]
    # 1 byte a texel against 8, plus the same header and level index (a few hundred bytes), and
    # a 1x1 / 2x2 level still takes one 16-byte block per face
    assert 0.12 < b["bc6h"] / b["rgba16f"] < 0.14


def test_radiance_above_the_half_range_is_stated_not_encoded():
    env = ingest.load("procedural:direction:intensity=1e6")
    out = R.measure([env], ["bright"], "small")
    assert "65504" in out["rows"][0]["skipped"]


def test_markdown_lists_every_profile(section):
    text = "\n".join(R.markdown(section))
    for name in section["profiles"]:
        assert f"| {name} |" in text


def test_split_sum_error_of_a_constant_environment_is_a_half_step(section):
    """A constant chain decodes within one half-float step, so every shaded sphere (the same DFG
    and E on both sides) moves by at most that step (2^-9 relative at 2.0, 2^-10 at [1, 2))."""
    for p in section["rows"][1]["profiles"][1:]:
        assert p["split_sum"]["worst"] <= 2.0**-9, p["profile"]


def test_split_sum_error_measures_the_decoded_chain():
    """The split-sum comparison sees what the encoder did: encoding the chain scaled by 1.1 shows as
    10 % on the metal spheres (their split sum is linear in the chain), less on the dielectric ones
    (their diffuse term is the same E on both sides); the real profiles on the sky stay far below."""
    from bake.writers import bc6h

    env = ingest.load("procedural:sky:sun=50")
    scaled = R.split_sum_errors(env, "small", lambda lv, name: bc6h.encode_levels([x * 1.1 for x in lv], name))
    honest = R.split_sum_errors(env, "small", lambda lv, name: bc6h.encode_levels(lv, name))
    for name in bc6h.PROFILES:
        mean, worst = scaled[name]
        # 0.1 from the scale, +- BC6H's own on the worst sphere (measured 0.023-0.038 here, `honest`)
        assert abs(worst - 0.1) < 0.04 and mean < worst, (name, scaled[name])
        assert 0 < honest[name][0] <= honest[name][1] < 0.05, (name, honest[name])
    # a slower profile is not worse in the split sum than fast (1 %: heuristics may tie differently)
    assert honest["basic"][0] <= honest["fast"][0] * 1.01
