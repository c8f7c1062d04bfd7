"""Procedural parameters: every generator x every parameter x every bad value is one clean
`error:` line (exit status 1) before anything is rendered; valid specs render the same bits as
before the range checks existed; a rendering never holds a non-finite or negative texel.

The cases are generated from bake.ingest.procedural.PARAMS, so a parameter added there is covered here
without listing it again.
"""

import hashlib

import numpy as np
import pytest

from bake import cli
from bake.ingest import procedural
from bake.errors import InputError, NonFiniteError

# Bad values by what a parameter is (each must be refused with the parameter's name).
NOT_NUMBERS = ["abc", "", "1,5x", "0x10", "1/2/3/4", "9" * 5000]
NON_FINITE = ["nan", "inf", "-inf", "1e999", "-1e999", "NaN", "Infinity"]
BAD = {
    "radiance": ["-1", "-1e-30", "1e31", "1e300"],
    "rgb": ["1/2", "1/nan/1", "1/-1/1", "inf/1/1", "1/1/1e31", "-0.5"],
    "radius": ["0", "-0", "180", "180.0001", "-5", "1e9"],
    "elevation": ["90.0001", "-90.5", "1e9", "-1e9", "360"],
    "azimuth": [],  # any finite azimuth is valid (it wraps)
    "dir": ["0/0/0", "-0/0/0", "1/2", "1/2/3/4", "nan/0/1", "1/inf/0", "a/b/c"],
}
BAD_SIZES = ["0", "1", "3", "7", "-2", "2.5", "1e999", "nan", "abc", "", "9" * 5000, "0x10", "1/2"]
UNKNOWN_KEYS = ["bogus", "Size", "elevaton", "turbidity"]
MALFORMED = ["novalue", "=1", "size"]


def _class(name, key):
    p = procedural.PARAMS[name][key]
    if p.kind == "dir":
        return "dir"
    if p.kind == "rgb":
        return "rgb"
    if key in ("value", "intensity", "sun", "sky", "ground"):
        return "radiance"
    return key


def _bad_param_cases():
    for name, params in procedural.PARAMS.items():
        for key in params:
            values = NON_FINITE + BAD[_class(name, key)]
            if procedural.PARAMS[name][key].kind != "dir":
                values = values + NOT_NUMBERS
            for v in values:
                yield pytest.param(f"procedural:{name}:{key}={v}", key, id=f"{name}-{key}={v[:12]}")
        for v in BAD_SIZES:
            yield pytest.param(f"procedural:{name}:size={v}", "size", id=f"{name}-size={v[:12]}")
        for k in UNKNOWN_KEYS + [k for other in procedural.PARAMS.values() for k in other if k not in params]:
            yield pytest.param(f"procedural:{name}:{k}=1", k, id=f"{name}-unknown-{k}")
        for part in MALFORMED:
            yield pytest.param(f"procedural:{name}:{part}", None, id=f"{name}-malformed-{part}")
        first = next(iter(params), "size")
        yield pytest.param(f"procedural:{name}:{first}=1,{first}=2", first, id=f"{name}-twice")


def _cli(capsys, *argv):
    with pytest.raises(SystemExit) as exc:
        cli.main(list(argv))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


@pytest.fixture
def no_rendering(monkeypatch, tmp_path):
    """Generators that fail the test if called, and a private (empty) cache folder."""
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path / "cache"))

    def refuse(*args):
        raise AssertionError("rendered before the parameters were validated")

    for name in procedural.GENERATORS:
        monkeypatch.setitem(procedural.GENERATORS, name, refuse)
    return tmp_path / "cache"


@pytest.mark.parametrize("spec, key", list(_bad_param_cases()))
def test_bad_parameter_is_one_error_line_before_any_rendering(spec, key, capsys, no_rendering):
    code, out, err = _cli(capsys, "info", spec)
    lines = err.strip().splitlines()
    assert code == 1, (spec, code, err)
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, (spec, err)
    assert "(expected " in lines[0], lines[0]
    if key is not None:
        assert key in lines[0], (spec, lines[0])
    assert len(lines[0]) < 400, "a huge value is quoted cut short"
    assert not (no_rendering / "procedural").exists() or not any((no_rendering / "procedural").iterdir())


@pytest.mark.parametrize("spec, key", list(_bad_param_cases())[::7])
def test_parse_spec_refuses_what_the_cli_refuses(spec, key):
    with pytest.raises(InputError) as exc:
        procedural.parse_spec(spec)
    if key is not None:
        assert key in str(exc.value)


def test_unknown_environment_and_not_a_spec():
    with pytest.raises(InputError, match="unknown procedural environment 'nope' .*expected one of sky, uniform"):
        procedural.parse_spec("procedural:nope")
    with pytest.raises(InputError, match="expected procedural:NAME"):
        procedural.parse_spec("sky")
    with pytest.raises(InputError, match="size"):
        procedural.parse_spec("procedural:sky", size=3)  # the caller's size passes the same rule


@pytest.mark.parametrize("spec, size", [
    ("procedural:sky:elevation=90,azimuth=-720,radius=179.9,sun=0,sky=0,ground=0", 2),
    ("procedural:sky:elevation=-90,radius=1e-6,sun=1e30", 4),
    ("procedural:uniform:value=0", 8),
    ("procedural:uniform:value=0/0.5/1e30,size=1e3", 1000),
    ("procedural:direction:dir=0/-1e-300/0,radius=0.001,intensity=0/0/0", 8),
    ("procedural:direction:elevation=-90,azimuth=1e300", 8),
    ("procedural:direction:dir=1e308/1e308/0", 8),  # the norm overflows: scaled first
    ("procedural:direction:dir=1e-320/0/0", 8),  # the norm underflows: scaled first
    ("procedural:axes:size=2.0", 2),
])
def test_edges_of_each_range_are_valid(spec, size, no_rendering):
    name, params, got = procedural.parse_spec(spec, size=8 if "size=" in spec else size)
    assert got == size and name == spec.split(":")[1]
    if "dir" in params:
        assert np.isclose(np.linalg.norm(params["dir"]), 1.0)


def test_parse_spec_fills_defaults_and_gives_the_size():
    name, params, size = procedural.parse_spec("procedural:sky:elevation=10", size=64)
    assert (name, size) == ("sky", 64)
    assert params == {"elevation": 10.0, "azimuth": 30.0, "radius": 0.27, "sun": 5.0e4, "sky": 1.0, "ground": 0.3}
    assert procedural.parse_spec("procedural:sky:size=32", size=64)[2] == 32  # the spec's own size wins
    assert procedural.parse_spec("procedural:axes")[2] == procedural.DEFAULT_SIZE
    _, p, _ = procedural.parse_spec("procedural:direction:dir=0/2/0")
    assert set(p) == {"dir", "radius", "intensity"} and p["dir"].tolist() == [0.0, 1.0, 0.0]


# sha256 (first 16 hex digits) of the float32 renderings made by bake/ingest/procedural.py before the
# range checks were added (commit 75ff8b0, this machine's numpy): the checks change no bit.
PINNED = {
    ("procedural:sky", 32): "255deeb6d423e787",
    ("procedural:sky:elevation=10,azimuth=-40,radius=0.5,sun=1e4,sky=2,ground=0.1", 32): "775e667817e47011",
    ("procedural:sky:elevation=90", 32): "21b6bafdec54b250",
    ("procedural:sky:size=64", None): "72a0e25937aeb876",
    ("procedural:uniform", 32): "4fcbec4ade9b5fcf",
    ("procedural:uniform:value=0.5/1/2", 32): "57d6d2103cec47b1",
    ("procedural:direction", 32): "0fcec0be8e66a342",
    ("procedural:direction:dir=0/1/0,radius=3,intensity=5", 32): "665d89b0cd63ffa3",
    ("procedural:direction:elevation=-20,azimuth=200,intensity=1/2/3", 32): "ea3d45126c4ebfdd",
    ("procedural:direction:radius=179", 32): "130d55bb07b715ec",
    ("procedural:axes", 32): "bfcee97d5f6d4535",
}


@pytest.mark.parametrize("spec, size", list(PINNED))
def test_valid_specs_render_the_same_bits_as_before(spec, size, monkeypatch):
    monkeypatch.setenv("BAKE_PROCEDURAL_CACHE", "0")
    data = procedural.make(spec, size=size).data
    assert data.dtype == np.float32
    assert hashlib.sha256(data.tobytes()).hexdigest()[:16] == PINNED[spec, size]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_a_rendering_with_a_bad_texel_is_refused_and_never_kept(bad, monkeypatch, tmp_path):
    """Valid parameters never give a bad texel; if a generator ever did, the non-finite policy
    check that files pass refuses it (and nothing is cached)."""
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path))
    real = procedural.sky

    def broken(params, size, where):
        env = real(params, size, where)
        env.data = env.data.copy()
        env.data[0, 1, 2, 1] = bad
        return env

    monkeypatch.setitem(procedural.GENERATORS, "sky", broken)
    with pytest.raises(NonFiniteError, match=r"1 pixel\(s\) are NaN, infinite or negative, first at x=2 y=1"):
        procedural.make("procedural:sky:size=16")
    assert not list(tmp_path.rglob("*.npy"))


def test_info_of_a_valid_spec_still_works(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path))
    code, out, err = _cli(capsys, "info", "procedural:uniform:value=0.25/0.5/1,size=8")
    assert code in (0, None) and err == ""
    assert "8x4" in out and "non-finite or negative" in out
