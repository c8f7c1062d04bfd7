"""`bake report`: one `--size small` run through the real command line (subprocess), asserted on
its report.json; the report's own numerical pieces (Pareto marking, bilinear table reads, the
brute-force polygon integral) against independent checks; bad input.

What "error falls as cost rises" means here, per product (each is a sweep along ONE knob with
everything else fixed, ordered by that knob; not along the Pareto front, which is monotone by
construction and so could never fail):

  specular    filtered and plain importance sampling, each ordered by samples per texel:
              error[k+1] <= 1.10 error[k] (NOISE below) and last <= 0.5 first. The 10 % margin
              is the estimator's noise: each texel's hashed rotation makes one setting's error a
              random variable whose spread at 16 - 32 texels per face is several per cent of
              itself; the second condition asks for a real fall, not noise.
              Also: the 2x working source beats the 1x one at the same samples.
  irradiance  SH without a window ordered by order: non-increasing within 1 % (truncating a
              projection can only lose energy; 1 % allows the discrete evaluation grid);
              order 3 adds nothing to order 2 for irradiance (A_3 = 0) and the test says so.
              Exact cube maps ordered by size: strictly falling.
  dfg         samples at the preset size, the table's node error: non-increasing within
              2e-7 absolute (float32 storage rounding of values <= 1) and last <= first / 100;
              table size at 768 samples, the RMS bilinear-read error: falls by >= 2x per doubling
              (bilinear error ~ h^2 f'' ~ 1/N^2 where f is smooth; the *max* read error sits in the
              steep low-n.v / low-roughness corner, which small tables do not resolve yet, and
              falls more slowly there, so it is not the quantity to test the rate on).
  ltc         table size: median error non-increasing within 10 % and the largest table below the
              smallest; below roughness 0.3 (where the fitted matrices change fastest, so the
              table's resolution matters) the median falls by >= 2x from the smallest to the largest.
              The floor is the LTC model's own error, which no table size removes (at roughness >= 0.3
              a --size full run finds 16 no worse than 64); the margin covers lights whose model and
              interpolation errors partly cancel.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # end to end, several seconds each: `make test-fast` leaves it out

NOISE = 0.10

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _bake(*args, env=None, cwd=None):
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "bake", *args], capture_output=True, text=True, env=e, cwd=cwd)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "rep"
    r = _bake("report", "--size", "small", str(out))
    assert r.returncode == 0, r.stderr
    return out, json.loads((out / "report.json").read_text()), r


def _product(rep, name):
    recs = [p for p in rep["products"] if p["product"] == name]
    assert recs, f"no {name} in the report"
    return recs[0]


def _along(settings, key):
    return sorted(settings, key=lambda s: s["params"][key])


def test_files_exist_and_pngs_are_images(run):
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.image as mpimg

    out, rep, _ = run
    names = ["report.json", "report.md"] + [f for p in rep["products"] for f in p["figures"]]
    if rep["preview"].get("figure"):
        names.append(rep["preview"]["figure"])
    for n in names:
        assert (out / n).is_file(), n
    for n in names:
        if n.endswith(".png"):
            assert (out / n).read_bytes()[:8] == PNG_MAGIC, n
            img = mpimg.imread(out / n)
            assert img.ndim == 3 and img.shape[0] > 50 and img.shape[1] > 50, (n, img.shape)
            assert float(img[..., :3].std()) > 0.01, f"{n} is blank"
    md = (out / "report.md").read_text()
    for p in rep["products"]:
        for f in p["figures"]:
            assert f"]({f})" in md
    # no temporary files left behind
    assert not [p for p in os.listdir(out) if p.startswith(".")]


def test_every_product_has_three_settings_and_machine_facts(run):
    _, rep, _ = run
    assert {p["product"] for p in rep["products"]} >= {"specular", "irradiance", "dfg", "ltc"}
    for p in rep["products"]:
        assert len(p["settings"]) >= 3, p["product"]
        for s in p["settings"]:
            assert np.isfinite(s["error"]["value"]) and s["error"]["value"] >= 0, s["id"]
            assert s["seconds"] > 0, s["id"]
        assert any(s["pareto"] for s in p["settings"]), p["product"]
    m = rep["machine"]
    for k in ("cpu_count", "platform", "versions", "threads", "date", "load_average_start"):
        assert m.get(k) is not None, k
    assert m["versions"]["warp"] and m["versions"]["numpy"]


def test_specular_error_falls_with_samples_and_source(run):
    _, rep, _ = run
    st = _product(rep, "specular")["settings"]
    for method in ("filtered", "plain"):
        seq = _along([s for s in st if s["params"]["method"] == method and s["params"]["source_scale"] == 2], "samples")
        assert len(seq) >= 3, method
        e = [s["error"]["value"] for s in seq]
        for a, b, s in zip(e, e[1:], seq[1:]):
            assert b <= (1 + NOISE) * a, (method, s["id"], e)
        assert e[-1] <= 0.5 * e[0], (method, e)
    by = {(s["params"]["method"], s["params"].get("samples"), s["params"]["source_scale"]): s for s in st}
    n = by[("filtered", 96, 2)]["error"]["value"]
    assert n < by[("filtered", 96, 1)]["error"]["value"]
    # filtered importance sampling beats plain at the same samples (the point of filtering)
    assert n < by[("plain", 96, 2)]["error"]["value"]


def test_irradiance_error_falls_with_order_and_map_size(run):
    _, rep, _ = run
    st = _product(rep, "irradiance")["settings"]
    sh = _along([s for s in st if s["params"].get("window") == "none" and "order" in s["params"]], "order")
    e = [s["error"]["value"] for s in sh]
    assert len(e) == 4
    for a, b in zip(e, e[1:]):
        assert b <= 1.01 * a, e
    assert e[2] == pytest.approx(e[1], rel=1e-9), "order 3 adds nothing to the irradiance (A_3 = 0)"
    assert e[3] < 0.8 * e[1]
    maps = _along([s for s in st if "map_size" in s["params"]], "map_size")
    em = [s["error"]["value"] for s in maps]
    assert len(em) >= 2 and all(b < a for a, b in zip(em, em[1:])), em


def test_dfg_error_falls_with_samples_and_size(run):
    _, rep, _ = run
    rec = _product(rep, "dfg")
    st = rec["settings"]
    seq = _along([s for s in st if s["params"]["size"] == rec["preset_size"]], "samples")
    e = [s["error"]["node_max"] for s in seq]
    assert len(e) >= 4
    for a, b in zip(e, e[1:]):
        assert b <= a + 2e-7, e
    assert e[-1] <= e[0] / 100, e
    sizes = _along([s for s in st if s["params"]["samples"] == 768], "size")
    r = [s["error"]["read_rms"] for s in sizes]
    assert len(r) >= 3
    for a, b in zip(r, r[1:]):
        assert b <= a / 2, r
    # the reference agrees with a coarser rule to float32 rounding (values <= 1: ulp 6e-8), i.e.
    # it is far more accurate than the presets it judges
    prod = [s for s in seq if s["preset"] == "production"][0]
    assert rec["reference_check"] <= 1.2e-7 and rec["reference_check"] < 0.01 * prod["error"]["node_max"]


def test_ltc_error_falls_with_size(run):
    _, rep, _ = run
    rec = _product(rep, "ltc")
    seq = _along(rec["settings"], "size")
    e = [s["error"]["value"] for s in seq]
    assert len(e) >= 3
    for a, b in zip(e, e[1:]):
        assert b <= (1 + NOISE) * a, e
    assert e[-1] < e[0], e
    low = [s["error"]["median_r<0.3"] for s in seq]
    assert low[-1] < 0.5 * low[0], low
    assert rec["reference_check"] < 1e-4  # the brute force is converged far below the errors it measures


def test_presets_quote_the_sweep(run):
    from bake.pipeline import config
    from bake.products import specular

    _, rep, _ = run
    measured = rep["presets"]["measured"]
    have = {(p["product"], p["preset"]) for p in measured}
    assert {("specular", q) for q in specular.QUALITY} <= have
    assert {("dfg", q) for q in config.QUALITY_PRESETS} <= have
    for p in measured:
        rec = [r for r in rep["products"] if r["product"] == p["product"] and r["env"] == p["env"]][0]
        s = [s for s in rec["settings"] if s["id"] == p["setting"]]
        assert len(s) == 1, p
        s = s[0]
        assert s["preset"] == p["preset"]
        assert p["error"] == s["error"]["value"] and p["seconds"] == s["seconds"]
        if p["product"] == "specular" and p["preset"] != "reference":
            assert s["params"]["samples"] == specular.QUALITY[p["preset"]] and s["params"]["source_scale"] == 2
        if p["product"] == "dfg":
            assert s["params"]["samples"] == config.QUALITY_PRESETS[p["preset"]]["dfg_samples"]
    # exactly one setting per preset and product
    for rec in rep["products"]:
        tags = [s["preset"] for s in rec["settings"] if s["preset"]]
        assert len(tags) == len(set(tags)), rec["product"]
    md = (run[0] / "report.md").read_text()
    for p in measured:
        assert p["setting"] in md


def test_area_lights_and_preview_sections_are_real(run):
    """Both modules ship with bake: their sections must be measured, not a stated reason."""
    _, rep, _ = run
    a = rep["area_lights"]
    assert a["available"], a.get("reason")
    assert a["approximations"], "an available section lists approximations"
    for x in a["approximations"]:
        assert {"name", "light", "error"} <= set(x)
    assert rep["preview"].get("figure"), rep["preview"]


def test_split_sum_section_measures_each_remedy(run):
    """The 'beyond the split sum' table (bake/analysis/report/split_sum.py) on procedural:sky (a
    5e4 sun): measured, four variants, and each remedy does what #16 asks of it on this sky. The
    bounds are the issue's targets, with the small report's brute-force noise (~0.012) as the
    floor: extraction >= 3x lower on the metal row; the fitted lookup lower than plain; both
    together no worse than extraction alone by more than the noise."""
    out, rep, _ = run
    sec = rep["split_sum"]
    assert sec["available"], sec.get("reason")
    row = {v["name"]: v for v in sec["rows"][0]["variants"]}
    assert list(row) == ["plain", "sun extracted", "fitted lookup", "both"]
    noise = sec["rows"][0]["brute_noise"]
    assert row["sun extracted"]["metal"] * 3 <= row["plain"]["metal"], row
    assert row["fitted lookup"]["metal"] < row["plain"]["metal"], row
    assert row["both"]["metal"] <= row["sun extracted"]["metal"] + noise, row
    assert "Beyond the split sum" in (out / "report.md").read_text()


def test_only_measures_the_named_sections(tmp_path):
    """--only: the named product sweeps and sections, the others stated as left out; an unknown
    name is one error line naming the choices (derived from the registry)."""
    from bake import ingest
    from bake.analysis import report as R
    from bake.errors import ConfigError

    rep, _ = R.run([ingest.load("procedural:sky")], "small", draw=False, only=["dfg", "area_lights"])
    assert [p["product"] for p in rep["products"]] == ["dfg"]
    assert rep["area_lights"]["available"]
    for name in ("bc6h", "split_sum"):
        assert not rep[name]["available"] and "--only" in rep[name]["reason"]
    assert set(R.section_names()) >= {"specular", "irradiance", "dfg", "ltc", "probes", "bc6h", "split_sum"}
    with pytest.raises(ConfigError, match="unknown section 'spec'"):
        R.run([], "small", draw=False, only=["spec"])


def test_numbers_other_than_times_are_deterministic_and_thread_independent(run, monkeypatch):
    """The same sweeps again in this process with one thread: every error is bit-identical."""
    from bake import ingest
    from bake.analysis.report import dfg, irradiance, specular

    _, rep, _ = run
    monkeypatch.setenv("BAKE_THREADS", "1")
    env = ingest.load("procedural:sky")
    again = [specular.sweep(env, "procedural:sky", "small")[0], irradiance.sweep(env, "procedural:sky", "small")[0],
             dfg.sweep("small")]
    for rec in again:
        old = _product(rep, rec["product"])
        assert [s["id"] for s in rec["settings"]] == [s["id"] for s in old["settings"]]
        for a, b in zip(rec["settings"], old["settings"]):
            assert a["error"] == b["error"], a["id"]


def test_pareto_marks_exactly_the_undominated():
    from bake.analysis.report.common import pareto

    rng = np.random.default_rng(3)
    pts = [{"error": {"value": float(e)}, "seconds": float(t)} for e, t in rng.uniform(0.01, 1, (60, 2))]
    pts.append({"error": {"value": 0.0}, "seconds": 5.0})  # the reference: never on the front
    pareto(pts)
    assert not pts[-1]["pareto"]
    for p in pts[:-1]:
        dominated = any(o["error"]["value"] <= p["error"]["value"] and o["seconds"] <= p["seconds"] and o is not p
                        for o in pts[:-1])
        assert p["pareto"] == (not dominated)


def test_bilinear_read_reproduces_nodes_and_linear_functions():
    from bake.analysis.report.dfg import bilinear

    n = 8
    c = (np.arange(n) + 0.5) / n
    table = (2.0 * c[None, :] - 3.0 * c[:, None] + 1.0)[..., None]  # linear in u and v
    assert np.allclose(bilinear(table, c, c), table, atol=1e-12)
    u = np.linspace(c[0], c[-1], 29)
    assert np.allclose(bilinear(table, u, u)[..., 0], 2.0 * u[None, :] - 3.0 * u[:, None] + 1.0, atol=1e-12)
    # clamp to edge outside the texel centres
    assert np.allclose(bilinear(table, [0.0], [0.0]), table[0, 0])


def test_polygon_brute_force_against_monte_carlo():
    """The report's brute-force GGX polygon integral against an independent seeded Monte Carlo
    estimate (cosine-weighted directions, a ray-plane inside test): within 5 standard errors."""
    from bake.analysis.report import polygon

    rng = np.random.default_rng(11)
    for nov, r in ((0.8, 0.4), (0.35, 0.7)):
        q = polygon.quads(nov, r, 1, seed=5)[0]
        c = q.mean(0)
        nrm = c / np.linalg.norm(c)
        m = 400_000
        u1, u2 = rng.random(m), rng.random(m)
        rad, ph = np.sqrt(u1), 2 * np.pi * u2
        l = np.stack([rad * np.cos(ph), rad * np.sin(ph), np.sqrt(1 - u1)], 1)
        t = (c @ nrm) / (l @ nrm)
        x = l * t[:, None]
        inside = t > 0
        for i in range(4):
            a, b = q[i], q[(i + 1) % 4]
            inside &= (np.cross(b - a, x - a) @ nrm) >= 0
        alpha = r * r
        est = np.where(inside, polygon.ggx_fcos(l, nov, alpha) * np.pi / l[:, 2], 0.0)
        bf = polygon.brute_force(q, nov, r)
        assert abs(est.mean() - bf) < 5 * est.std() / np.sqrt(m), (nov, r, est.mean(), bf)


def test_bad_input_is_one_error_line_and_no_output(tmp_path):
    out = tmp_path / "rep"
    r = _bake("report", "--env", str(tmp_path / "missing.hdr"), str(out))
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and "missing.hdr" in lines[-1], r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()
    f = tmp_path / "afile"
    f.write_text("x")
    r = _bake("report", str(f))
    assert r.returncode != 0 and r.stderr.strip().startswith("error: ") and "afile" in r.stderr
    r = _bake("report", str(tmp_path / "no" / "such" / "dir"))
    assert r.returncode != 0 and r.stderr.strip().startswith("error: ")
    r = _bake("report", "--env", "procedural:nosuch", str(out))
    assert r.returncode != 0 and "error: " in r.stderr and not out.exists()


def test_cli_prints_the_presets(run):
    _, rep, r = run
    for p in rep["presets"]["measured"]:
        assert f"{p['preset']}: {p['setting']}" in r.stdout
    assert "wrote" in r.stdout


def test_json_only_writes_the_json_alone(run, tmp_path):
    """`--json-only` goes through report.write(json_only=True): report.json and nothing else."""
    from bake.analysis import report

    _, rep, _ = run
    files = report.write(tmp_path, rep, {"x.png": b"not written"}, json_only=True)
    assert sorted(os.listdir(tmp_path)) == ["report.json"] and len(files) == 1
    assert json.loads((tmp_path / "report.json").read_text()) == rep


# ---------------------------------------------------------------------------- per panorama class
# bake/analysis/report/specular_classes.py: sky, sun, interior, each method for the bright texels.
# Near the front: no setting beats the chosen method at the production count by more than
# FRONT_ERROR_TOL in error (NOISE: the estimator's spread, as above) AND FRONT_TIME_TOL in kernel
# CPU seconds at once. 2x in time: the timed calls take 0.01-0.2 CPU-s at --size small, where one
# run to the next on the shared 2-core machine differs by up to ~2x (measured: the same chain's
# CPU seconds 0.012 .. 0.031 across methods that run bit-identical chains on the sky).
FRONT_ERROR_TOL = 1.0 + NOISE
FRONT_TIME_TOL = 2.0


def _classes(rep):
    sec = rep["specular_classes"]
    assert sec["available"], sec
    return sec


def test_specular_classes_section_has_every_class_and_method(run):
    from bake.analysis import report as R

    out, rep, _ = run
    sec = _classes(rep)
    assert "specular_classes" in R.section_names()  # --only specular_classes
    md = (out / "report.md").read_text()
    assert "## Specular: error against time per class" in md
    assert [c["class"] for c in sec["classes"]] == ["sky", "sun", "interior"]
    for c in sec["classes"]:
        methods = {s["params"]["method"] for s in c["settings"]}
        assert len(methods) >= 3 and {sec["chosen"], sec["before"]} <= methods, (c["class"], methods)
        assert (out / c["figure"]).read_bytes()[:8] == PNG_MAGIC and f"]({c['figure']})" in md
        # the class an environment stands for is the one the stated rule gives it
        assert [r["class"] for r in sec["classified"] if r["env"] == c["env"]] == [c["class"]]
        for s in c["settings"]:
            assert np.isfinite(s["error"]["value"]) and s["error"]["value"] > 0 and s["seconds"] > 0, s["id"]
        # the chosen method and the one before it are the same chain where there are <= 64 lights
        same = all(s["same_as_chosen"] for s in c["settings"] if s["params"]["method"] == sec["before"])
        assert same == (max(v[0] for v in c["lights"].values()) <= 64), (c["class"], c["lights"])


def test_specular_class_error_falls_with_samples(run):
    """Per class and method, ordered by samples: error[k+1] <= (1 + NOISE) error[k] and the last
    <= 0.5 x the first (16x the samples: noise alone would fall 4x; the floor is the blur bias
    and, for plain IS, the texel-centre difference)."""
    _, rep, _ = run
    for c in _classes(rep)["classes"]:
        for m in {s["params"]["method"] for s in c["settings"]}:
            seq = _along([s for s in c["settings"] if s["params"]["method"] == m], "samples")
            e = [s["error"]["value"] for s in seq]
            assert len(e) >= 3, (c["class"], m)
            for a, b in zip(e, e[1:]):
                assert b <= (1 + NOISE) * a, (c["class"], m, e)
            assert e[-1] <= 0.5 * e[0], (c["class"], m, e)


def test_chosen_method_is_near_the_front_at_the_production_count(run):
    """No method but the 8x-mean threshold (with the cut at eps 1/16 or 1/8) beats the chosen one
    at S = 96 by more than the tolerances (FRONT_*). The 8x threshold does, in error, on the sun
    and the interior: it makes the halo texels between 8x and 16x the mean lights too
    (docs/specular.md: kept at 16x because in the production 256 chain it costs 1.2-1.4x the CPU,
    its cut-error pass reading every light); pinned here so the report's claim fails when it stops
    being true. On the sky (no texel above 8x the mean) it is the chosen chain itself."""
    from bake.analysis.report.specular_classes import METHODS, beaten_by

    low = {k for k, v in METHODS.items() if v[1].get("LIGHT_KAPPA") == 8.0}
    assert low == {"8x mean", "8x mean eps 1/8"}
    _, rep, _ = run
    sec = _classes(rep)
    for c in sec["classes"]:
        prod = [s for s in c["settings"] if s["chosen"] and s["params"]["samples"] == 96]
        assert len(prod) == 1 and prod[0]["preset"] == "production"
        beaten = beaten_by(c["settings"], prod[0], FRONT_ERROR_TOL, FRONT_TIME_TOL)
        assert not [s["id"] for s in beaten if s["params"]["method"] not in low], (c["class"], beaten)
        for m in low:
            at = [s for s in c["settings"] if s["params"]["method"] == m and s["params"]["samples"] == 96][0]
            if c["class"] == "sky":
                assert at["same_as_chosen"], (m, at)
            else:
                assert at["error"]["value"] < prod[0]["error"]["value"] / FRONT_ERROR_TOL, (c["class"], m, at, prod[0])


def test_class_rule_and_method_constants():
    """The rule on three built environments (a sun disk, lamps all round, a smooth sky) and the
    bright part's figures against their definitions; a method's constants are restored after it,
    also when its block raises."""
    from bake.analysis.report import specular_classes as C
    from bake.envmap import EnvMap
    from bake.products import specular as S

    n = C.CLASS_CUBE
    d = S.texel_directions("cube", n, n, np.arange(6 * n * n)).astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sky = 1.0 + 0.5 * np.clip(d[:, 1], 0, 1)
    sun = sky.copy()
    sun[np.argmax(d @ np.array([0.0, 0.6, 0.8]))] = 1e5  # one texel: 1e5 x omega against ~4 pi x 1.2
    lamps = sky.copy()
    at = np.random.default_rng(1).choice(d.shape[0], 200, replace=False)
    lamps[at] = 500.0
    got = {}
    for name, lum in (("sky", sky), ("sun", sun), ("interior", lamps)):
        env = EnvMap("cube", np.repeat(lum[:, None], 3, axis=1).reshape(6, n, n, 3).astype(np.float32))
        got[name] = C.classify(env)
        # the figures from their definitions (float64; grey texels: luminance = radiance)
        w = lum * env.solid_angles().reshape(-1)
        b = lum > S.LIGHT_KAPPA * w.sum() / env.solid_angles().sum()
        assert got[name][1]["count"] == b.sum()
        assert got[name][1]["share"] == pytest.approx(w[b].sum() / w.sum(), rel=1e-9)
        if b.any():
            r = np.linalg.norm((d[b] * w[b, None]).sum(0)) / w[b].sum()
            assert got[name][1]["concentration"] == pytest.approx(r, rel=1e-5)  # float32 texel directions
    assert {k: v[0] for k, v in got.items()} == {"sky": "sky", "sun": "sun", "interior": "interior"}
    old = (S.LIGHTS_CAP, S.LIGHT_CUT_EPS, S.LIGHT_KAPPA)
    with pytest.raises(RuntimeError):
        with C.method("cap 64"):
            assert S.LIGHTS_CAP == 64
            raise RuntimeError
    with C.method("8x mean") as kw:
        assert S.LIGHT_KAPPA == 8.0 and kw == {}
    with C.method("8x mean eps 1/8") as kw:
        assert (S.LIGHT_KAPPA, S.LIGHT_CUT_EPS, S.LIGHTS_CAP) == (8.0, 0.125, 0) and kw == {}
    # every light method states all three constants, so it does not follow the defaults; the
    # chosen one states the defaults (what bake does)
    for name, (_, consts, kw) in C.METHODS.items():
        assert kw or set(consts) == {"LIGHTS_CAP", "LIGHT_CUT_EPS", "LIGHT_KAPPA"}, name
    assert {k: getattr(S, k) for k in C.METHODS[C.CHOSEN][1]} == C.METHODS[C.CHOSEN][1]
    with C.method("plain IS") as kw:
        assert kw == {"lod_bias": -100.0, "lights": False}
    assert (S.LIGHTS_CAP, S.LIGHT_CUT_EPS, S.LIGHT_KAPPA) == old
