"""Shape-only tables kept on disk (bake/resample/store.py: resampling plans, texel solid angles,
chain level weights): what is read back gives the same bits as what is computed afresh; a
damaged, truncated or foreign file is never used; the folder stays within its budget;
BAKE_PLAN_CACHE=0 writes nothing."""

import numpy as np
import pytest

from bake import runtime
from bake.resample import store as plan_store
from bake.envmap import EnvMap
from bake.resample import clear_plans, resample


@pytest.fixture
def store(tmp_path, monkeypatch):
    runtime.warp()  # initialised with the suite's kernel cache before the plans move
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(plan_store, "MIN_TEXELS", 1)
    clear_plans()
    yield tmp_path / "plans"
    clear_plans()


def env(h=64, w=128, seed=3):
    rng = np.random.default_rng(seed)
    return EnvMap("latlong", (rng.random((1, h, w, 3)) * 4 + 0.1).astype(np.float32))


def plans(folder, kind="plan"):
    """The files of one kind of table ("plan", "texel_weights", "level_weights")."""
    plan_store.wait()  # tables are written on a thread of their own
    return sorted(p for p in folder.glob("*.tables") if header(p).get("key", "").startswith(f"('{kind}'"))


def header(path):
    import json

    try:
        with open(path, "rb") as f:
            return json.loads(f.readline())
    except ValueError:  # a damaged header
        return {}


@pytest.mark.parametrize("src,to,size", [("latlong", "cube", 24), ("cube", "latlong", 96), ("latlong", "sphere", 48)])
def test_plan_read_back_gives_the_same_bits(store, src, to, size):
    e = env() if src == "latlong" else resample(env(), src, 32)
    clear_plans()
    fresh = resample(e, to, size).data
    assert len(plans(store)) >= 1
    clear_plans()  # memory forgotten: this conversion reads the file
    again = resample(e, to, size).data
    assert fresh.tobytes() == again.tobytes()


def damage(path, how):
    b = bytearray(path.read_bytes())
    if how == "truncated":
        b = b[: len(b) // 2]
    elif how == "flipped":
        b[len(b) // 2] ^= 0x40  # inside the taps: only the checksum can tell
    elif how == "header":
        b = b.replace(b'"arrays": [["', b'"arrays": [["x', 1)  # a name that is not expected
    path.write_bytes(bytes(b))


@pytest.mark.parametrize("how", ["truncated", "flipped", "header"])
def test_damaged_table_is_computed_again(store, how):
    e = env()
    fresh = resample(e, "cube", 24).data
    files = plans(store) + plans(store, "texel_weights") + plans(store, "level_weights")
    assert len(files) == 3
    for path in files:
        damage(path, how)
    damaged = {p: p.read_bytes() for p in files}
    clear_plans()
    again = resample(e, "cube", 24).data
    assert fresh.tobytes() == again.tobytes()
    plan_store.wait()
    assert all(p.read_bytes() != damaged[p] for p in files)  # each rewritten whole


def test_store_stays_within_budget(store, monkeypatch):
    e = env()
    for n in (8, 12, 16):
        resample(e, "cube", n)
    files = plans(store)
    others = [p for p in store.glob("*.tables") if p not in files]
    for p in others:
        p.unlink()
    assert len(files) == 3
    sizes = {p: p.stat().st_size for p in files}
    newest_two = sorted(files, key=lambda p: p.stat().st_mtime)[1:]
    plan_store._trim(store, budget=sum(sizes[p] for p in newest_two))
    assert plans(store) == sorted(newest_two)


def test_cache_off_writes_nothing(store, monkeypatch):
    monkeypatch.setenv("BAKE_PLAN_CACHE", "0")
    resample(env(), "cube", 24)
    assert not store.exists() or not plans(store)


def test_key_separates_shapes(store):
    """Two sources of different sizes to one destination: two plans, each giving its own bits."""
    a, b = env(64, 128), env(32, 64)
    ra, rb = resample(a, "cube", 16).data, resample(b, "cube", 16).data
    assert len(plans(store)) == 2
    clear_plans()
    assert resample(b, "cube", 16).data.tobytes() == rb.tobytes()
    assert resample(a, "cube", 16).data.tobytes() == ra.tobytes()


def test_unwritable_cache_is_not_an_error(tmp_path, monkeypatch, capfd):
    """A cache folder that cannot be made (its path is a file) costs the next run its plan,
    nothing else: the conversion gives the same bits and nothing reaches stderr."""
    runtime.warp()
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("")
    monkeypatch.setenv("BAKE_CACHE_DIR", str(blocked))
    monkeypatch.setattr(plan_store, "MIN_TEXELS", 1)
    clear_plans()
    got = resample(env(), "cube", 24).data
    plan_store.wait()
    monkeypatch.setenv("BAKE_PLAN_CACHE", "0")
    clear_plans()
    assert resample(env(), "cube", 24).data.tobytes() == got.tobytes()
    assert capfd.readouterr().err == ""
