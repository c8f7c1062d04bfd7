"""The base of the scene products (bake/products/<name>/ with `scene_product = True`: lightmap,
probes, reflection_probes): what reading a glTF scene means for the product protocol. It lives
in the scene stage, not in bake.products, so that the products' shared module imports nothing a
product without a scene would run (bake.pipeline.keys hashes every module a product's code can
import: the output gate's layouts included)."""

import math
from pathlib import Path

from bake.products import BaseProduct, option_check

SCENE_EXTS = (".gltf", ".glb")  # the scene files a scene product reads (glTF 2.0)


class SettingChecks:
    """The range checks of a scene product's check_settings over its settings `p`, each a ConfigError
    naming the command's option (--key; option_check turns it into `products.<name>.<key>`)."""

    def __init__(self, p):
        self.p = p

    def need(self, cond, key, what):
        if not cond:
            from bake.errors import ConfigError

            raise ConfigError("--" + key.replace("_", "-"), what)

    def integer(self, key, lo, hi):
        v = self.p.get(key)
        self.need(isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi, key,
                  f"{v!r} is out of range (expected an integer from {lo} to {hi})")

    def number(self, key, lo, hi, lo_open=False):
        v = self.p.get(key)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v <= hi and (
            v > lo if lo_open else v >= lo)
        self.need(ok, key, f"{v!r} is out of range (expected a number {'>' if lo_open else '>='} {lo} and <= {hi})")

    def positive(self, key, optional=False):
        v = self.p.get(key)
        if optional and v is None:
            return
        self.need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0, key,
                  f"{v!r} (expected a finite number > 0)")

    def scene(self):
        """`scene` names a glTF 2.0 file by its extension (the file itself is validate's)."""
        scene = self.p.get("scene")
        self.need(isinstance(scene, str) and Path(scene).suffix.lower() in SCENE_EXTS, "scene",
                  f"{scene!r} (expected a glTF 2.0 scene, .gltf or .glb)")


class SceneProduct(BaseProduct):
    """A product a glTF scene calls for (lightmap, probes, reflection_probes): `scene_product`, the
    [scene.<name>] table and plan_scene (the protocol); its settings name the `scene` file (and a
    TOML `sidecar`), which with the buffers and images the scene names are the files it reads
    (bake.scene.gltf.input_files). A subclass gives `check(p)`, its own settings check raising
    ConfigErrors that name the option."""

    scene_product = True

    @staticmethod
    def check(p):
        return None

    @staticmethod
    def scene_path(s):
        """The scene file of build()'s settings: the resolved path the graph hands over
        (s["files"][0], files()'s first), else s["scene"] as given."""
        from pathlib import Path

        files = s.get("files")
        return Path(files[0]) if files else Path(s["scene"])

    @staticmethod
    def sidecar_path(s):
        """The sidecar of build()'s settings, resolved like the scene (files() lists it last)."""
        from pathlib import Path

        if s.get("sidecar") is None:
            return None
        files = s.get("files")
        return Path(files[-1]) if files else Path(s["sidecar"])

    @staticmethod
    def _resolved(path, cfg):
        """A path the config names, against the config's folder (bake.pipeline.config.source_path's
        rule, not imported: the config imports the products)."""
        from pathlib import Path

        q = Path(path)
        base = getattr(cfg, "base_dir", None)
        return str(q if q.is_absolute() or base is None else Path(base) / q)

    def files(self, p, cfg):
        from bake.scene import gltf

        scene = self._resolved(p["scene"], cfg)
        sidecar = self._resolved(p["sidecar"], cfg) if p.get("sidecar") is not None else None
        return [str(f) for f in gltf.input_files(scene, sidecar)]

    def validate(self, p, key, where, cfg):
        """The settings (check), the scene and sidecar files exist, and no output overwrites one of
        the files the scene reads."""
        from pathlib import Path

        from bake.errors import ConfigError

        option_check(where, key, lambda: self.check(p))
        scene = self._resolved(p["scene"], cfg)
        if not Path(scene).is_file():
            raise ConfigError(where, f"{key}.scene: {scene} is not a file (expected the glTF scene)")
        if p.get("sidecar") is not None and not Path(self._resolved(p["sidecar"], cfg)).is_file():
            raise ConfigError(where, f"{key}.sidecar: {self._resolved(p['sidecar'], cfg)} is not a file "
                                     "(expected a TOML sidecar)")
        if cfg is not None and "output" in p:
            from bake.gates.outputs import same_file

            for f in self.planned_files(p["output"], p):
                for i in self.files(p, cfg):
                    if same_file(Path(cfg.output_dir) / f, i):
                        raise ConfigError(where, f"{key}.output: {f!r} is the input {i} (expected outputs that do "
                                                 "not overwrite the scene, its buffers or its sidecar)")
