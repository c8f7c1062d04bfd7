"""Writers of the lightmap product: one image per (basis, atlas) and a JSON that says what each
texel holds and how a shader reads it.

    write_lightmaps(out, layers, meta, fmt="rgba16f", overrange="error")   -> Written
    planned_files(out, bases, atlases)   every path a write creates, in write order (JSON last)
    pack(basis, coeffs) / unpack(basis, texels)   bases.Fit coefficients <-> texel channels

Files (OUT names the set; nothing is written at OUT itself unless it is the .json):

    OUT .exr or .json  <stem>.<basis>.<atlas>.exr   one OpenEXR per basis and atlas, every layer
                                                    of the basis in it as named channels
    OUT .ktx2 / .dds   <stem>.<layer>.<atlas>.ktx2  one 2D RGBA texture per layer (3 channels of
                                                    the basis, alpha = 1), single mip level
    always             <stem>.json                  the description (below)

and the occlusion channels asked for (OCCLUSION: ao, bent_normal, sky_visibility), named like a
basis whose layers are the channels:

    OUT .exr or .json  <stem>.occlusion.<atlas>.exr  one OpenEXR per atlas, channels ao,
                                                    bent_normal.X .Y .Z, sky_visibility (those asked)
    OUT .ktx2 / .dds   <stem>.<channel>.<atlas>.ktx2 one RGBA texture per channel: ao and
                                                    sky_visibility in R (G B repeat it), the bent
                                                    normal's x y z in R G B; A = 1

AO and sky visibility are cosine-weighted fractions in [0, 1]; the bent normal is a unit vector
in the world frame, stored as signed floats (OCCLUSION holds the sentences the JSON carries).

<atlas> is the atlas index (0, 1, ...). A basis is a list of RGB layers (LAYERS); the texel
channels of `layers[basis]` are those layers in order, R G B within each:

    basis        layers (EXR channels / KTX2-DDS file <layer>)        channels
    irradiance   R G B              (one layer, bare names)           E                       3
    hl2          hl2_0 hl2_1 hl2_2  (hl2_k.R ...)                     E_0, E_1, E_2           9
    sh_l1        sh_l1_0 .. sh_l1_3 (L00, L1-1 ~ y, L10 ~ z, L11 ~ x) L_00, L_1-1, L_10, L_11 12
    ahd          ahd_A ahd_D ahd_h  (h: R G B = x y z, tangent space) A, D, h                 9

OpenEXR holds any number of named channels, so a basis is one file there (readers list the
channels as layers: `hl2_0.R`); KTX2 and DDS textures hold at most RGBA, so each RGB layer is a
texture of its own. No mip chain: a lightmap's charts are padded for bilinear lookups at level 0
only; a box-filtered level would mix neighbouring charts.

Pixels. Rows top first in every container (OpenEXR increasingY, KTX2 KTXorientation "rd", DDS),
so row 0 is v = 0 of the glTF TEXCOORD_1 convention (bake/scene/unwrap.py: v down, texel (i, j)
centred at ((i + 1/2) / W, (j + 1/2) / H)). `fmt` rgba16f stores binary16 (EXR half), rgba32f
binary32, bc6h (.ktx2 / .dds only) BC6H_UF16 blocks of unsigned halves, `bc6h` picking the encoder
profile (bake.writers.bc6h.PROFILES): it holds no negative value, so it suits the irradiance and
hl2 layers, not sh_l1's signed coefficients or ahd's direction (refused by the range policy
below, like any value a format cannot hold). The range policy is bake.writers.packing.fit_range with each file's format: NaN is
always an error; values the format cannot hold (|x| > 65504 in half) are an error under
overrange="error" and clamped, with a logged count, under "clamp". Every file of the set is
checked before the first one is written. Irradiance in glTF units reaches 1e5 (sunlight, lux):
half float cannot hold it, rgba32f can.

The description (<stem>.json, beside the images; bake.writers.tables.write_json): per basis its
files per atlas, its layers and channel packing, the convention (meta["conventions"][basis], the
bases.py Basis.convention() dicts) and the shader sentences (SHADER, from bases.py's docstring);
the atlas sizes; the UV convention and the tangent frame of the tangent-space bases; per mesh
the entries of meta["meshes"] ({"name", "atlas": [k, ...], ...figures such as error
estimates}), copied as given; with occlusion channels, "occlusion": their files per atlas, and
per channel its meaning, range, encoding and channels; every other meta key under "settings"
(meta["seconds"] is left out: timings would make the bytes differ between runs).

Atomicity. The whole set is written through bake.fileio.atomic_set: every file goes to a
temporary beside its target and all are renamed together at the end; a failure anywhere
leaves every target as it was and no temporary behind. The JSON is discarded first and renamed
last, so a JSON that exists always describes the images beside it. A set opened by the caller
(the product's write, with the glTF copy) takes these files in. Bytes are deterministic: OpenEXR
headers carry the pinned date (bake.writers.image.image_spec), KTX2 KVD holds no time.

References: OpenEXR, ImfChannelList.h, "Layers" (channel C of layer L is named "L.C"); Khronos
KTX 2.0 specification sec. 4 (KTXorientation); the bases' references in bases.py.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bake.errors import BakeError, ConfigError, FormatError
from bake.scene.bases import BASES


OUT_EXTS = (".exr", ".ktx2", ".dds", ".json")
TEXEL_FORMATS = ("rgba16f", "rgba32f", "bc6h")
TEXTURE_ONLY_FORMATS = ("bc6h",)  # block-compressed: a KTX2 / DDS texture, not an OpenEXR channel
CONTAINER_NAMES = {".exr": "OpenEXR", ".ktx2": "KTX 2.0", ".dds": "DDS"}
RGB = ("R", "G", "B")


@dataclass(frozen=True)
class Layer:
    """Three channels of a basis: one EXR layer, or one KTX2 / DDS texture."""

    name: str  # EXR layer name and the <layer> of a texture's file name
    symbol: str  # the stored quantity, in bases.py's notation
    meaning: str
    coeff: str  # the bases.Fit coefficient it comes from
    index: int = None  # row of that coefficient (hl2's k, sh_l1's i), None for an (N, 3) one


LAYERS = {
    "irradiance": (Layer("irradiance", "E", "irradiance E = int_H(n) L_i(w) (n . w) dw, RGB", "E"),),
    "hl2": tuple(Layer(f"hl2_{k}", f"E_{k}", f"E_{k} = int_H(n) L_i(w) max(m_{k} . w, 0) dw, RGB "
                       f"(m_{k} the Valve direction {k}, tangent space)", "E", k) for k in range(3)),
    "sh_l1": tuple(Layer(f"sh_l1_{i}", f"L_{s}", f"L_{s} = int_H(n) L_i(w) Y_{s}(w) dw, RGB ({axis})", "L", i)
                   for i, (s, axis) in enumerate((("00", "constant"), ("1-1", "y"), ("10", "z"), ("11", "x")))),
    "ahd": (Layer("ahd_A", "A", "ambient irradiance A, RGB", "A"),
            Layer("ahd_D", "D", "directional irradiance D, RGB", "D"),
            Layer("ahd_h", "h", "unit direction h, tangent space, R G B = x y z (z >= 0)", "h")),
}
CHANNELS = {basis: 3 * len(layers) for basis, layers in LAYERS.items()}


@dataclass(frozen=True)
class OcclusionLayer:
    """One occlusion channel (bake.scene.lighting.occlusion): its channels in
    <stem>.occlusion.<atlas>.exr, or one RGBA texture <stem>.<name>.<atlas>.ktx2 / .dds."""

    name: str  # the setting's name, the <layer> of a texture's file name
    exr: tuple  # its channel names in the occlusion OpenEXR
    meaning: str
    range: list
    encoding: str

    @property
    def count(self):
        return len(self.exr)


# OCCLUSION_NAME is the <basis> of the occlusion OpenEXR's file name; the channels in the order
# of bake.products.lightmap.build.OCCLUSION_CHANNELS (a file holds those asked for, in this order).
OCCLUSION_NAME = "occlusion"
OCCLUSION = {
    "ao": OcclusionLayer(
        "ao", ("ao",), "ambient occlusion AO = (1/pi) int_H(n) V_d(w) (n . w) dw: the cosine-weighted fraction of "
        "the hemisphere about the shading normal n with nothing within ao_distance along w (Landis 2002); "
        "ao_distance unbounded: AO = sky visibility", [0.0, 1.0],
        "linear fraction, 1 = unoccluded, 0 = fully occluded; textures: R (G and B repeat R, A = 1)"),
    "bent_normal": OcclusionLayer(
        "bent_normal", ("bent_normal.X", "bent_normal.Y", "bent_normal.Z"),
        "bent normal: the normalised mean of the unoccluded cosine-distributed directions about n (Landis 2002); "
        "n where every direction is occluded", [-1.0, 1.0],
        "unit vector in the WORLD frame (glTF: +Y up, -Z forward; bake.scene.model), components stored as signed "
        "floats x y z (not 0.5 n + 0.5); textures: R G B = x y z, A = 1; renormalise after filtering"),
    "sky_visibility": OcclusionLayer(
        "sky_visibility", ("sky_visibility",),
        "sky visibility V = (1/pi) int_H(n) V_inf(w) (n . w) dw: the cosine-weighted fraction of the hemisphere "
        "about n from which a ray escapes the scene (no hit at any distance)", [0.0, 1.0],
        "linear fraction, 1 = open sky, 0 = none; textures: R (G and B repeat R, A = 1)"),
}

UNITS = ("irradiance E in the scene's glTF units (lux where lights are in lux), NOT divided by pi: "
         "a Lambertian surface of albedo rho shows rho E / pi")
UV = {"attribute": "TEXCOORD_1", "origin": "top-left", "v": "down",
      "texel_centre": "texel (i, j) = image column i, row j is centred at ((i + 0.5) / W, (j + 0.5) / H)",
      "rows": "row 0 of every image file is v = 0 (OpenEXR increasingY, KTX2 orientation rd, DDS top first)"}
# bake/scene/raster.py's tangent frame: the frame hl2 and ahd are stored in
TANGENT_FRAME = ("per triangle from the lightmap UVs (Lengyel 2001): t = dP/du of TEXCOORD_1 made orthogonal "
                 "to the interpolated shading normal n, b = s (n x t), s = sign((n x t) . dP/dv) the "
                 "handedness of the TEXCOORD_1 map (with v down, b points down the image); (t, b, n) is not "
                 "the normal map's MikkTSpace frame: express n' in this frame")

# How a shader reads each basis (bases.py's module docstring, in terms of the stored layers).
SHADER = {
    "irradiance": [
        "E = irradiance.rgb (EXR: R G B)",
        "outgoing Lambert radiance = albedo * E / pi; exact for the texel's own shading normal (no normal map)",
    ],
    "hl2": [
        "E_k = hl2_k.rgb, k = 0, 1, 2",
        "m_0 = (-1/sqrt6, 1/sqrt2, 1/sqrt3), m_1 = (-1/sqrt6, -1/sqrt2, 1/sqrt3), m_2 = (sqrt(2/3), 0, 1/sqrt3) "
        "(McTaggart 2004), tangent space",
        "d_k = max(m_k . n', 0)^2 / sum_j max(m_j . n', 0)^2, E(n') = sum_k d_k E_k "
        "(Green 2007, sec. 2), n' the normal-map normal in the tangent frame",
        "the flat normal reads mean_k E_k: 0.789 E under a uniform sky, 0.577 E for light along n",
    ],
    "sh_l1": [
        "L_i = sh_l1_i.rgb, i = 0..3: L00, L1-1 (y), L10 (z), L11 (x), real SH in Ramamoorthi & Hanrahan "
        "2001 order and signs, world frame (glTF: +Y up, -Z forward)",
        "linear: E(n) = c0 + c . n, c0 = sqrt(pi)/2 L00, c = sqrt(pi/3) (L11, L1-1, L10) "
        "(Ramamoorthi & Hanrahan 2001, eq. 8; n the world normal)",
        "geomerics: R0 = c0, R1 = c / 2, r = |R1| / R0, q = (1 + n . R1/|R1|) / 2, p = 1 + 2 r, "
        "a = (1 - r) / (1 + r), E = R0 (a + (1 - a)(p + 1) q^p) (Hazel 2015; non-negative)",
        "the convention's `reconstruction` names the one the bake was made for",
    ],
    "ahd": [
        "A = ahd_A.rgb, D = ahd_D.rgb, h = ahd_h.rgb (renormalise after filtering)",
        "E(n') = A + D max(n' . h, 0), n' in the tangent frame (RTR4 sec. 10.3.3); "
        "the flat normal reads exactly E (A + D h_z = E(n))",
    ],
}


@dataclass
class Written:
    """What write_lightmaps wrote: `paths` in write order (the JSON last), `files` {basis:
    [[path of each layer file] per atlas]} (EXR: one path per atlas) and, with occlusion
    channels, files["occlusion"] likewise (occlusion_layout), `description` the JSON."""

    paths: list
    files: dict
    description: dict = field(default_factory=dict)

    @property
    def json(self):
        return self.paths[-1]


# ---------------------------------------------------------------------------- texel channels

def pack(basis, coeffs):
    """bases.Fit coefficients {name: (N, 3) or (N, K, 3)} -> (N, CHANNELS[basis]) float64 texels
    in the layer order of LAYERS (R G B within each layer)."""
    cols = []
    for layer in _layers(basis):
        c = np.asarray(coeffs[layer.coeff], np.float64)
        cols.append(c[:, layer.index] if layer.index is not None else c)
    return np.concatenate(cols, axis=1)


def unpack(basis, texels):
    """Inverse of `pack`: (..., CHANNELS[basis]) -> {coefficient name: (..., 3) or (..., K, 3)}."""
    texels = np.asarray(texels)
    parts = {}
    for j, layer in enumerate(_layers(basis)):
        parts.setdefault(layer.coeff, []).append((layer.index, texels[..., 3 * j:3 * j + 3]))
    return {name: (np.stack([x for _, x in rows], axis=-2) if rows[0][0] is not None else rows[0][1])
            for name, rows in parts.items()}


def _layers(basis):
    if basis not in LAYERS:
        raise FormatError("lightmap", f"unknown basis {basis!r} (expected one of {', '.join(BASES)})")
    return LAYERS[basis]


# ---------------------------------------------------------------------------- names

def container(out):
    """The image container of OUT: .exr (for .exr and .json), .ktx2 or .dds; ConfigError otherwise."""
    out = Path(out)
    ext = out.suffix.lower()
    if ext not in OUT_EXTS:
        raise ConfigError(out, f"unknown lightmap output extension {ext!r} (expected one of {' '.join(OUT_EXTS)}; "
                               ".json writes OpenEXR images beside it)")
    return ".exr" if ext == ".json" else ext


def description_path(out):
    """<stem>.json beside the images."""
    out = Path(out)
    return out.with_name(f"{out.stem}.json")


def layout(out, bases, atlases):
    """{basis: [[path of each file] per atlas]} for `bases` (in BASES order) and `atlases` atlases."""
    out = Path(out)
    ext = container(out)
    bad = [b for b in bases if b not in BASES]
    if bad:
        raise FormatError(out, f"unknown lightmap basis {', '.join(map(repr, bad))} (expected some of {', '.join(BASES)})")
    files = {}
    for basis in [b for b in BASES if b in bases]:
        if ext == ".exr":
            files[basis] = [[out.with_name(f"{out.stem}.{basis}.{a}.exr")] for a in range(atlases)]
        else:
            files[basis] = [[out.with_name(f"{out.stem}.{layer.name}.{a}{ext}") for layer in LAYERS[basis]]
                            for a in range(atlases)]
    return files


def occlusion_channels(channels):
    """`channels` (occlusion channel names) in OCCLUSION order; FormatError for an unknown one."""
    channels = list(channels or ())
    bad = [c for c in channels if c not in OCCLUSION]
    if bad or len(set(channels)) != len(channels):
        raise FormatError("lightmap", f"occlusion channels {channels!r} (expected distinct names from "
                                      f"{', '.join(OCCLUSION)})")
    return [c for c in OCCLUSION if c in channels]


def occlusion_layout(out, channels, atlases):
    """[[path of each file] per atlas] of the occlusion channels `channels`: OpenEXR one
    <stem>.occlusion.<atlas>.exr holding them all, KTX2 / DDS one <stem>.<channel>.<atlas><ext>
    per channel; [] without channels."""
    out = Path(out)
    ext = container(out)
    channels = occlusion_channels(channels)
    if not channels:
        return []
    if ext == ".exr":
        return [[out.with_name(f"{out.stem}.{OCCLUSION_NAME}.{a}.exr")] for a in range(atlases)]
    return [[out.with_name(f"{out.stem}.{c}.{a}{ext}") for c in channels] for a in range(atlases)]


def planned_files(out, bases, atlases, occlusion=()):
    """Exactly the paths `write_lightmaps(out, ...)` creates for these bases, occlusion channels
    and atlas count, in write order: the bases' images, the occlusion images, then <stem>.json."""
    images = [p for per_atlas in layout(out, bases, atlases).values() for group in per_atlas for p in group]
    images += [p for group in occlusion_layout(out, occlusion, atlases) for p in group]
    return images + [description_path(out)]


# ---------------------------------------------------------------------------- checks

def check_options(out, fmt, zstd, dds_header, bc6h=None):
    """The writer's option rules for OUT (container, format, zstd, dds_header, bc6h), as
    ConfigErrors naming the option, before any work -> the container (`container`)."""
    ext = container(out)
    if fmt not in TEXEL_FORMATS:
        raise ConfigError("format", f"{fmt!r} is not a lightmap texel format (expected one of {', '.join(TEXEL_FORMATS)})")
    if fmt in TEXTURE_ONLY_FORMATS and ext == ".exr":
        raise ConfigError("format", f"{fmt} is a KTX2 / DDS texture format (expected OUT .ktx2 or .dds, or format "
                                    f"rgba16f / rgba32f for OpenEXR)")
    from bake.writers.bc6h import check_pairing

    check_pairing(fmt, bc6h, fmt_key="format", profile_key="bc6h")
    if zstd and ext != ".ktx2":
        raise ConfigError("zstd", f"zstd supercompression is a KTX2 feature (expected OUT .ktx2, got {Path(out).suffix})")
    if dds_header is not None and ext != ".dds":
        raise ConfigError("dds_header", f"applies to .dds output only (got {Path(out).suffix})")
    return ext


def _check_layers(out, layers):
    """(bases in BASES order, atlas count, [(H, W)] per atlas); FormatError naming what is wrong."""
    if not isinstance(layers, dict) or not layers:
        raise FormatError(out, "no lightmap layers to write (expected {basis: [atlas arrays]})")
    bases = [b for b in BASES if b in layers]
    unknown = sorted(set(layers) - set(BASES))
    if unknown:
        raise FormatError(out, f"unknown lightmap basis {', '.join(map(repr, unknown))} (expected some of {', '.join(BASES)})")
    counts = {b: len(layers[b]) for b in bases}
    if len(set(counts.values())) != 1 or not counts[bases[0]]:
        raise FormatError(out, f"atlas counts {counts} (expected every basis to have the same number of atlases, >= 1)")
    n = counts[bases[0]]
    sizes = []
    for a in range(n):
        shapes = {b: np.shape(layers[b][a]) for b in bases}
        for b, s in shapes.items():
            if len(s) != 3 or s[2] != CHANNELS[b] or s[0] < 1 or s[1] < 1:
                raise FormatError(out, f"{b} atlas {a} has shape {s} (expected (H, W, {CHANNELS[b]}): "
                                       f"{', '.join(l.name for l in LAYERS[b])}, RGB each)")
        hw = {s[:2] for s in shapes.values()}
        if len(hw) != 1:
            raise FormatError(out, f"atlas {a} sizes differ between bases: {shapes} (expected one H x W per atlas)")
        sizes.append(hw.pop())
    return bases, n, sizes


def _mesh_entries(out, meshes, atlases):
    """meta["meshes"] as given, with each entry's atlas indices checked (an index that names no
    atlas would send an engine to the wrong texture)."""
    entries = []
    for k, m in enumerate(meshes or []):
        if not isinstance(m, dict) or not isinstance(m.get("name"), str):
            raise FormatError(out, f"meta meshes[{k}] = {m!r} (expected a dict with a name and atlas indices)")
        atl = m.get("atlas", [])
        atl = [atl] if isinstance(atl, (int, np.integer)) else list(atl)
        if not all(isinstance(x, (int, np.integer)) and -1 <= x < atlases for x in atl):
            raise FormatError(out, f"mesh {m['name']!r}: atlas {atl} (expected indices in [0, {atlases}), or -1 for "
                                   "a mesh of zero area)")
        entries.append({**m, "atlas": [int(x) for x in atl]})
    return entries


def _check_occlusion(out, occlusion, sizes):
    """The occlusion channels of `occlusion` ({channel: [(H, W, OCCLUSION[c].count) per atlas]}) in
    OCCLUSION order, each atlas the size of the bases' ones; FormatError naming what is wrong."""
    if not occlusion:
        return []
    if not isinstance(occlusion, dict):
        raise FormatError(out, "occlusion layers (expected {channel: [atlas arrays]})")
    channels = occlusion_channels(list(occlusion))
    for c in channels:
        if len(occlusion[c]) != len(sizes):
            raise FormatError(out, f"occlusion {c}: {len(occlusion[c])} atlases (expected {len(sizes)}, as the bases)")
        for a, (h, w) in enumerate(sizes):
            x = np.asarray(occlusion[c][a])
            if x.shape != (h, w, OCCLUSION[c].count) or x.dtype.kind != "f":
                raise FormatError(out, f"occlusion {c} atlas {a} is {x.dtype} {x.shape} (expected float "
                                       f"({h}, {w}, {OCCLUSION[c].count}): {' '.join(OCCLUSION[c].exr)})")
    return channels


def _occlusion_entry(channels, ext, files, ao_distance):
    exr = ext == ".exr"
    names = [ch for c in channels for ch in OCCLUSION[c].exr]
    entries = {}
    for j, c in enumerate(channels):
        o = OCCLUSION[c]
        entry = {"meaning": o.meaning, "range": o.range, "encoding": o.encoding}
        if exr:
            entry["channels"] = list(o.exr)
        else:
            entry["file"] = j
            entry["channels"] = ["R"] if o.count == 1 else ["R", "G", "B"]
        if c == "ao":
            entry["ao_distance"] = ao_distance  # metres; None: unbounded
        entries[c] = entry
    packing = (f"one OpenEXR per atlas, channels {' '.join(names)}" if exr else
               f"one {CONTAINER_NAMES[ext]} RGBA texture per channel and atlas ({', '.join(channels)})")
    return {"packing": packing, "channels": entries,
            "files": [[Path(p).name for p in group] for group in files],
            "estimator": "Monte Carlo, cosine-weighted hemisphere sampling about the texel's shading normal; "
                           "directions below the geometric surface count as occluded"}


# ---------------------------------------------------------------------------- writing

def _write_exr(path, pixels, channel_names, pixel_type, attrs):
    """One OpenEXR scanline file with named channels (bake.writers.image.image_spec: the pinned
    date, the compression of its pixel type), through the atomic temporary-then-rename of bake.fileio."""
    from bake.fileio import atomic_path
    from bake.writers.image import image_spec, write_oiio

    h, w, c = pixels.shape
    spec = image_spec(w, h, c, pixel_type, exr=True, attrs=attrs)
    spec.channelnames = tuple(channel_names)
    with atomic_path(path) as tmp:
        write_oiio(tmp, [np.ascontiguousarray(pixels, dtype=np.float32)], [spec], where=path)


def _exr_channels(basis):
    layers = LAYERS[basis]
    if len(layers) == 1:  # a one-layer basis keeps bare R G B: any viewer shows it
        return list(RGB)
    return [f"{layer.name}.{c}" for layer in layers for c in RGB]


def _basis_entry(basis, ext, files, convention):
    exr = ext == ".exr"
    layers = []
    for j, layer in enumerate(LAYERS[basis]):
        entry = {"name": layer.name, "symbol": layer.symbol, "meaning": layer.meaning}
        if exr:
            entry["channels"] = _exr_channels(basis)[3 * j:3 * j + 3]
        else:
            entry["file"] = j
            entry["channels"] = ["R", "G", "B"]
        layers.append(entry)
    packing = (f"one OpenEXR per atlas, channels {' '.join(_exr_channels(basis))}" if exr else
               f"one {CONTAINER_NAMES[ext]} RGBA texture per layer and atlas ({', '.join(l.name for l in LAYERS[basis])}), "
               "RGB = the layer, A = 1")
    return {"space": convention.get("space"), "packing": packing, "layers": layers,
            "files": [[Path(p).name for p in group] for group in files],  # beside the JSON
            "shader": SHADER[basis], "convention": convention}


def write_lightmaps(out, layers, meta, fmt="rgba16f", overrange="error", zstd=False, dds_header=None, bc6h=None,
                    occlusion=None):
    """Write the lightmap atlases `layers` ({basis: [(H, W, CHANNELS[basis]) float arrays, one per
    atlas]}), the occlusion channels `occlusion` ({channel: [(H, W, OCCLUSION[channel].count) per
    atlas]}, optional) and their description (module docstring) -> Written.

    meta: "conventions" {basis: Basis.convention()} (required for every basis written), "meshes"
    [{"name", "atlas", ...}] (optional), any other JSON-able settings. fmt: rgba16f | rgba32f |
    bc6h (.ktx2 / .dds). overrange: "error" | "clamp" (bake.writers.packing.fit_range). zstd: KTX2
    supercompression. dds_header: "dx10" | "legacy" for .dds. bc6h: the BC6H profile with fmt bc6h."""
    from bake.fileio import atomic_set
    from bake.writers import tables
    from bake.writers.image import fit_pixels, pixel_type
    from bake.writers.packing import FORMATS, fit_range

    out = Path(out)
    ext = check_options(out, fmt, zstd, dds_header, bc6h)
    bases, atlases, sizes = _check_layers(out, layers)
    conventions = meta.get("conventions") or {}
    missing = [b for b in bases if not isinstance(conventions.get(b), dict)]
    if missing:
        raise FormatError(out, f"no convention for {', '.join(missing)} in the lightmap meta (expected "
                               "meta['conventions'][basis] = the basis's convention())")
    occ = _check_occlusion(out, occlusion, sizes)
    files = layout(out, bases, atlases)
    occ_files = occlusion_layout(out, occ, atlases)
    json_path = description_path(out)

    # every image of the set, fitted to its format before any file is written (the range policy
    # fails on the first bad file, with nothing on disk)
    ptype = pixel_type(out.with_suffix(".exr"), fmt) if ext == ".exr" else None
    jobs = []
    for basis in bases:
        for a in range(atlases):
            x = np.asarray(layers[basis][a])
            if x.dtype.kind != "f":
                raise FormatError(out, f"{basis} atlas {a} has dtype {x.dtype} (expected float texels)")
            targets = files[basis][a]
            attrs = {"bake:product": "lightmap", "bake:basis": basis, "bake:atlas": a}
            if ext == ".exr":
                fitted = fit_pixels(targets[0], x, dtype=ptype, overrange=overrange)
                jobs.append((targets[0], fitted, _exr_channels(basis), attrs))
            else:
                for j, (target, layer) in enumerate(zip(targets, LAYERS[basis])):
                    fitted = fit_range(x[..., 3 * j:3 * j + 3], FORMATS[fmt], overrange=overrange, where=target)
                    jobs.append((target, fitted, None, {**attrs, "bake:layer": layer.name}))
    for a in range(atlases if occ else 0):
        attrs = {"bake:product": "lightmap", "bake:basis": OCCLUSION_NAME, "bake:atlas": a}
        if ext == ".exr":
            x = np.concatenate([np.asarray(occlusion[c][a]) for c in occ], axis=-1)
            fitted = fit_pixels(occ_files[a][0], x, dtype=ptype, overrange=overrange)
            jobs.append((occ_files[a][0], fitted, [ch for c in occ for ch in OCCLUSION[c].exr], attrs))
        else:
            for target, c in zip(occ_files[a], occ):
                x = np.asarray(occlusion[c][a])
                rgb = np.repeat(x, 3, axis=-1) if x.shape[-1] == 1 else x  # a scalar in R, repeated in G B
                fitted = fit_range(rgb, FORMATS[fmt], overrange=overrange, where=target)
                jobs.append((target, fitted, None, {**attrs, "bake:layer": c}))

    doc = {"product": "lightmap", "container": CONTAINER_NAMES[ext], "format": fmt, "units": UNITS, "uv": UV,
           "tangent_frame": meta.get("tangent_frame", TANGENT_FRAME),
           "atlases": [{"index": a, "width": int(w), "height": int(h)} for a, (h, w) in enumerate(sizes)],
           "bases": {b: _basis_entry(b, ext, files[b], conventions[b]) for b in bases},
           "meshes": _mesh_entries(out, meta.get("meshes"), atlases)}
    if occ:
        doc["occlusion"] = _occlusion_entry(occ, ext, occ_files, meta.get("ao_distance"))
    settings = {k: v for k, v in meta.items() if k not in _NOT_SETTINGS}
    if settings:
        doc["settings"] = settings

    paths = []
    try:
        with atomic_set() as fileset:
            fileset.discard_first(json_path)  # an index of the set: gone before any image is replaced
            for target, pixels, names, attrs in jobs:
                if ext == ".exr":
                    _write_exr(target, pixels, names, ptype, attrs)
                else:
                    from bake.writers.texture import write_texture

                    opts = {"dds_header": dds_header or "dx10"} if ext == ".dds" else {}
                    md = {k.replace(":", "."): str(v) for k, v in attrs.items()}
                    write_texture(target, [np.asarray(pixels, np.float32)], kind="2d", fmt=fmt, metadata=md,
                                  supercompress="zstd" if zstd else None, overrange=overrange, bc6h_profile=bc6h,
                                  **opts)
                paths.append(str(target))
            tables.write_json(json_path, doc)  # last: renamed after every image
            paths.append(str(json_path))
    except OSError as exc:
        raise BakeError(out, f"cannot write: {exc.strerror or exc} (no partial file was left)") from exc
    written = {b: [[str(p) for p in g] for g in files[b]] for b in bases}
    if occ:
        written[OCCLUSION_NAME] = [[str(p) for p in g] for g in occ_files]
    return Written(paths=paths, files=written, description=doc)


# meta keys described elsewhere in the JSON (or timings, which would make its bytes differ)
_NOT_SETTINGS = ("conventions", "meshes", "seconds", "tangent_frame", "occlusion_channels", "occlusion_files")
