"""The convert product: an environment resampled into another layout or cube packing.

Written by OUT's extension: an image (bake.writers.envmap: .exr .hdr .pfm .tif, PNG/JPEG
previews), or a texture (.ktx2 / .dds, bake.writers.texture, one mip level): `to` cube as a cube
map, a one-face layout (latlong, octahedral, ...) as a 2D texture; the write setting
`pixel_format` rgba16f / rgba32f, or bc6h for a texture (the write setting `bc6h` picks the
encoder profile, bake.writers.bc6h). A config's `format` offers rgba16f / rgba32f (EXR_FORMATS)
and, for a .ktx2 / .dds output, bc6h with its `bc6h` profile.
"""

from dataclasses import dataclass
from pathlib import Path

from bake.products import EXR_FORMATS, BaseProduct, mean_error, option_check, setting
from bake.resample import DENSITY
from bake.writers.bc6h import DEFAULT_PROFILE as BC6H_DEFAULT
from bake.writers.bc6h import PROFILES as BC6H_PROFILES
from bake.writers.bc6h import check_pairing
from bake.writers.envmap import TARGETS
from bake.writers.packing import OVERRANGE_POLICIES

TEXTURE_EXTS = (".ktx2", ".dds")
OVERRANGE_HELP = ("Values the output cannot hold (above 65504 in half-float EXR, above 1.69e38 or below 0 in .hdr, inf): "
                  "fail (default) or clamp them (lossy, opt-in, logged with a count). NaN always fails.")


def layout_of(to):
    """The layout a `to` value is computed in: cube packings and faces are a cube."""
    from bake.layouts.cube import PACKINGS

    return "cube" if to in (*PACKINGS, "faces") else to


def texture_kind(to, ext, where=None):
    """"cube" or "2d": how a .ktx2 / .dds `ext` stores the result of `to`: a cube map for `to`
    cube, a 2D texture for a one-face layout (latlong, octahedral, ...); ConfigError for a cube
    packing (a texture stores six faces, not a cross) or a layout of several faces."""
    from bake import layouts
    from bake.errors import ConfigError

    layout = layout_of(to)
    if layout == "cube":
        if to != "cube":
            raise ConfigError(where, f"a texture stores a cube as six faces, not as {to} (expected to = cube for {ext}, "
                                     "or an image output for a packing)")
        return "cube"
    faces = layouts.get(layout).faces
    if faces != 1:
        raise ConfigError(where, f"{layout} has {faces} faces (expected a cube or a one-face layout in a {ext} texture)")
    return "2d"


class Convert(BaseProduct):
    name = "convert"
    rank = 0
    reads_source = True
    code_roots = ("bake.products.convert", "bake.resample")  # the resampler is the product

    @dataclass
    class Settings:
        to: str = setting(choices=TARGETS, required=True, fill=False, help=None)
        size: int = setting(type="integer", minimum=1, maximum=16384, required=True, fill=False,
                            help="Face width (lat-long: full width).")
        density: float = setting(DENSITY, type="number", minimum=1.0, maximum=16.0,
                                 help="Sub-samples per source texel side inside each destination texel's footprint.")
        overrange: str = setting("error", choices=OVERRANGE_POLICIES, help=OVERRANGE_HELP)
        format: str = setting(choices=(*EXR_FORMATS, "bc6h"), help="Pixels of an .exr / .tif / .ktx2 / .dds output: "
                              "rgba16f (half, the .exr default) or rgba32f (float: keeps values above 65504); bc6h "
                              "(.ktx2 / .dds: BC6H_UF16 blocks, unsigned).")
        bc6h: str = setting(choices=tuple(BC6H_PROFILES), help="The BC6H encoder's profile with format bc6h (default "
                            f"{BC6H_DEFAULT}; bake.writers.bc6h.PROFILES).")

    def validate(self, p, key, where, cfg):
        from bake.errors import BakeError, ConfigError
        from bake.gates import budget

        try:
            budget.check_layout_size(layout_of(p["to"]), p["size"], f"{key}.size", per_texel=budget.PER_OUTPUT_TEXEL)
        except BakeError as exc:
            raise ConfigError(where, f"{key}.size: {exc.what}") from None
        fmt, bc6h, out = p.get("format"), p.get("bc6h"), p.get("output")
        option_check(where, key, lambda: check_pairing(fmt, bc6h, out, fmt_key="format", profile_key="bc6h",
                                                       out_word="output"))
        if out is not None and Path(out).suffix.lower() in TEXTURE_EXTS:
            try:  # what _write_texture refuses, before the bake
                texture_kind(p["to"], Path(out).suffix.lower())
            except ConfigError as exc:
                raise ConfigError(where, f"{key}.to: {exc.what}") from None

    def planned_files(self, out, p):
        if "{face}" not in out:
            return [out]
        from bake import layouts

        names = layouts.get("paraboloid" if p["to"] == "paraboloid" else "cube").face_names
        return [out.replace("{face}", f) for f in names]

    def build(self, s, env):
        from bake.resample import resample

        layout = layout_of(s["to"])
        out = resample(env, layout, s["size"], density=s.get("density", DENSITY))
        meta = {"layout": layout, "to": s["to"], "size": s["size"]}
        # the two sphere means (~70 ms for a 2k map) only where the error is recorded (a config
        # run's cache entry), not for a command that does not print it (bake.products: build)
        def error():
            return {"metric": "relative change of the sphere-mean luminance", "value": mean_error([out], env)[0]}

        return {"data": out.data}, meta, error

    def load(self, arrays, meta):
        from bake.envmap import EnvMap

        return EnvMap(meta["layout"], arrays["data"])

    def write(self, out, arrays, meta, ws, source_label=None):
        from bake.writers.envmap import write_envmap

        if Path(str(out)).suffix.lower() in TEXTURE_EXTS:
            return self._write_texture(str(out), self.load(arrays, meta), meta, ws)
        if ws.get("bc6h") is not None:
            from bake.errors import ConfigError

            raise ConfigError("bc6h", f"the BC6H profile applies to .ktx2 / .dds output with format bc6h (got {out})")
        packing = meta["to"] if meta["layout"] == "cube" and meta["to"] != "cube" else None
        return write_envmap(str(out), self.load(arrays, meta), packing=packing, fmt=ws.get("pixel_format"),
                            overrange=ws.get("overrange", "error"), exposure=ws.get("exposure", 0.0))

    def _write_texture(self, out, env, meta, ws):
        """A .ktx2 / .dds OUT: a cube map for `to` cube, a 2D texture for a one-face layout."""
        from bake.writers.texture import write_texture

        kind = texture_kind(meta["to"], Path(out).suffix.lower(), out)
        opts = {"dds_header": ws.get("dds_header") or "dx10"} if Path(out).suffix.lower() == ".dds" else {}
        md = {"bake.product": "convert", "bake.layout": meta["layout"]}
        levels = [env.data if kind == "cube" else env.data[0]]
        return [str(p) for p in write_texture(out, levels, kind=kind, fmt=ws.get("pixel_format") or "rgba16f",
                                              metadata=md, supercompress="zstd" if ws.get("zstd") else None,
                                              overrange=ws.get("overrange", "error"), bc6h_profile=ws.get("bc6h"),
                                              **opts)]


PRODUCT = Convert()
