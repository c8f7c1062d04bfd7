"""The planner and a source's `sun = "extract"` (bake.ingest.sun.sun_matters): extraction runs only
when a scene's material would see the split sum spread a sun, and `bake plan` says so either way;
where no material would, the source is read whole (the plan overrides it to sun = "keep")."""

from bake.pipeline import config as C
from bake.pipeline import planner


def _decisions(plan):
    return {d.name: d for d in plan.decisions}


def test_smooth_metal_keeps_the_extraction():
    sources = {"sky": {"input": "procedural:sky", "sun": "extract"}}
    plan = planner.plan({"materials": [{"name": "chrome", "roughness": [0.2, 0.2], "metal": True}]}, sources)
    d = _decisions(plan)["sun"]
    assert d.needed and "chrome" in d.reason and "extract" in d.reason
    assert not plan.sources  # the source stays as the config says


def test_diffuse_or_rough_scenes_read_the_map_whole():
    sources = {"sky": {"input": "procedural:sky", "sun": "extract"}}
    for mats, why in (([{"name": "plaster", "diffuse_only": True}], "diffuse-only"),
                      ([{"name": "rubber", "roughness": [0.9, 1.0]}], "rougher than 0.75")):
        plan = planner.plan({"materials": mats}, sources)
        d = _decisions(plan)["sun"]
        assert not d.needed and why in d.reason, d.reason
        assert plan.sources == {"sky": {"sun": "keep"}}


def test_no_sun_key_no_decision():
    plan = planner.plan({"materials": [{"name": "chrome", "roughness": [0.2, 0.2], "metal": True}]},
                        {"sky": {"input": "procedural:sky"}})
    assert "sun" not in _decisions(plan)


def test_config_applies_the_plans_override(tmp_path):
    """Through a whole config: the resolved source of a diffuse-only scene says sun = "keep"."""
    cfg = tmp_path / "c.toml"
    cfg.write_text('[sources.sky]\ninput = "procedural:sky"\nsun = "extract"\n\n'
                   '[scene]\nmaterials = [{name = "plaster", diffuse_only = true}]\n')
    c = C.load(cfg)
    assert c.sources["sky"]["sun"] == "keep"
    cfg.write_text('[sources.sky]\ninput = "procedural:sky"\nsun = "extract"\n\n'
                   '[scene]\nmaterials = [{name = "chrome", metal = true, roughness = [0.1, 0.3]}]\n')
    assert C.load(cfg).sources["sky"]["sun"] == "extract"


def test_extracted_sun_reaches_the_gltf_target(tmp_path):
    """sun = "extract" in a config run: the glTF target carries the extracted sun as a
    KHR_lights_punctual directional light beside EXT_lights_image_based (the chain's meta brings
    the residual's lights to the target), and the same config without it has no punctual light."""
    import json
    import struct

    import numpy as np

    from bake.pipeline import scheduler

    def glb_json(path):
        data = path.read_bytes()
        jlen = struct.unpack_from("<I", data, 12)[0]
        return json.loads(data[20:20 + jlen])

    docs = {}
    for sun in ("extract", "keep"):
        data = {"bake": {"quality": "draft"},
                "sources": {"sky": {"input": "procedural:sky:size=1024", "sun": sun}},
                "scene": {"size": 32, "lut_size": 16, "targets": ["gltf", "filament"], "overrange": "clamp",
                          "materials": [{"name": "chrome", "metal": True, "roughness": [0.2, 0.2]}]}}
        cfg = C.from_dict(data, tmp_path / "c.toml", output_dir=tmp_path / sun)
        scheduler.run(cfg, cache=tmp_path / "cache")
        docs[sun] = glb_json(tmp_path / sun / "gltf.glb")
        raw = (tmp_path / sun / "filament.ktx2").read_bytes()
        k = raw.find(b"bake.suns\x00")
        docs[sun + ".filament"] = json.loads(raw[k + 10:raw.index(b"\x00", k + 10)]) if k >= 0 else None
    lights = docs["extract"]["extensions"]["KHR_lights_punctual"]["lights"]
    assert len(lights) == 1 and lights[0]["type"] == "directional" and lights[0]["intensity"] > 0
    assert "EXT_lights_image_based" in docs["extract"]["extensions"]
    assert "KHR_lights_punctual" not in docs["keep"].get("extensions", {})
    # the Filament target carries the sun as LightManager Type::SUN parameters in its KTX2 metadata
    (fs,) = docs["extract.filament"]
    assert fs["type"] == "SUN" and fs["intensity"] > 0 and 0 < fs["sunAngularRadius"] < 5
    assert abs(np.linalg.norm(fs["direction"]) - 1) < 1e-9 and docs["keep.filament"] is None
