"""One entry point for textures: the container follows OUT's extension.

    write_texture("ibl.ktx2", levels, kind="cube", fmt="rgba16f", metadata={"bake.sh": ...})

`levels` is the mip chain, largest first:
  cube: float32 arrays (6, N, N, C), faces +X,-X,+Y,-Y,+Z,-Z in the OpenGL / KTX2 orientation
        (bake.kernels.layouts), rows top first;
  2d:   float32 arrays (H, W, C), rows top first.

| extension | container | formats |
|---|---|---|
| .ktx2 | KTX 2.0 (bake.writers.ktx2) | rgba16f rgba32f b10g11r11 e5b9g9r9 rg16f rg32f bc6h; zstd optional |
| .dds  | DDS, DX10 header, or legacy header for rgba16f/rgba32f (bake.writers.dds) | same seven |
| .exr  | OpenEXR envmap cube / latlong, tiled mips or a file per mip (bake.writers.exr) | rgba16f rgba32f rg16f rg32f |

`metadata`: str keys -> str/bytes (or anything JSON-serialisable, stored as JSON). In KTX2 it is
key/value data (KTXwriter and KTXorientation "rd" are added); in EXR it becomes `bake:*` string
attributes; DDS has no place for it (it is dropped there with a log line naming the keys).

`bc6h_profile` (fast | basic | slow | best, default basic; bake.writers.bc6h.PROFILES) is the BC6H
encoder's quality, and only goes with fmt="bc6h": given with any other format it is an error, so a
--bc6h that would do nothing never passes silently.
"""

import json
import logging
from pathlib import Path

from bake.errors import FormatError
from bake.writers.packing import FORMATS, OVERRANGE_POLICIES, check_bc6h_profile

log = logging.getLogger("bake.writers")

CONTAINERS = (".ktx2", ".dds", ".exr")




def check_container_options(ext, zstd, dds_header):
    """--zstd only for a .ktx2 OUT, --dds-header only for a .dds one (`ext`: OUT's lower-case
    extension): ConfigErrors naming the option, before any work."""
    from bake.errors import ConfigError

    if zstd and ext != ".ktx2":
        raise ConfigError("--zstd", f"zstd supercompression is a KTX2 feature (expected OUT .ktx2, got {ext})")
    if dds_header and ext != ".dds":
        raise ConfigError("--dds-header", f"applies to .dds output only (got {ext})")


def _metadata_values(metadata):
    out = {}
    for key, value in (metadata or {}).items():
        out[key] = value if isinstance(value, (str, bytes, bytearray)) else json.dumps(value, separators=(",", ":"))
    return out


def write_texture(path, levels, *, kind="cube", fmt="rgba16f", metadata=None, supercompress=None,
                  overrange="error", bc6h_profile=None, **options):
    """Write a texture, choosing the container from the extension. Returns the paths written.

    options: dds_header="dx10"|"legacy" (.dds); exr_mips="tiled"|"files", envmap="latlong" (.exr).
    """
    path = Path(path)
    ext = path.suffix.lower()
    if fmt not in FORMATS:
        raise FormatError(path, f"unknown texel format {fmt!r} (expected one of {', '.join(FORMATS)})")
    if overrange not in OVERRANGE_POLICIES:
        raise FormatError(path, f"unknown overrange policy {overrange!r} (expected one of {', '.join(OVERRANGE_POLICIES)})")
    allowed = {".ktx2": set(), ".dds": {"dds_header"}, ".exr": {"exr_mips", "envmap"}}
    if ext not in allowed:
        raise FormatError(path, f"no texture container for extension {ext!r} (expected one of {', '.join(CONTAINERS)})")
    unknown = set(options) - allowed[ext]
    if unknown:
        raise FormatError(path, f"option(s) {', '.join(sorted(unknown))} do not apply to {ext} "
                                f"(expected {', '.join(sorted(allowed[ext])) or 'none'})")
    if supercompress is not None and ext != ".ktx2":
        raise FormatError(path, f"supercompression {supercompress!r} is a KTX2 feature (expected .ktx2 or none)")
    check_bc6h_profile(fmt, bc6h_profile, path)
    md = _metadata_values(metadata)
    if ext == ".ktx2":
        from bake.writers.ktx2 import write_ktx2

        return write_ktx2(path, levels, kind=kind, fmt=fmt, metadata=md, supercompress=supercompress,
                          overrange=overrange, bc6h_profile=bc6h_profile)
    if ext == ".dds":
        from bake.writers.dds import write_dds

        if md:
            log.info("%s: DDS has no metadata block; not stored: %s", path, ", ".join(sorted(md)))
        return write_dds(path, levels, kind=kind, fmt=fmt, header=options.get("dds_header", "dx10"),
                         overrange=overrange, bc6h_profile=bc6h_profile)
    from bake.writers.exr import write_exr

    return write_exr(path, levels, kind=kind, fmt=fmt, envmap=options.get("envmap"),
                     mips=options.get("exr_mips", "tiled"), metadata=md, overrange=overrange)
