"""Benchmark: OpenEXR compressions for bake's outputs, file size against write (and read) time.

Maps (bake's own float32 outputs, so the mantissas are those a product writes):
  cross     a 512 cube (hcross 2048x1536) resampled from a 1k panorama of ../shared/data
            upsampled 2x (the issue 20 job)
  lat-long  that cube resampled back to a 2048x1024 lat-long
each stored as half and as float, with every compression OpenImageIO's OpenEXR writer offers
here; then the 1k panoramas of ../shared/data as half, ZIP against PIZ. Times are the best of
RUNS (default 3), wall and process CPU seconds (OpenEXR's threads included); the load average
is printed. "lossless" compares the pixels read back with those written.

  .venv/bin/python bench/bench_exr_compression.py      (bake.writers.image.EXR_COMPRESSION)
"""

import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))
RUNS = int(os.environ.get("BENCH_RUNS", "3"))
CODECS = os.environ.get("CODECS", "none,rle,zips,zip,piz,pxr24,b44,dwaa,dwab,htj2k32,htj2k256").split(",")


def write_read(path, pixels, pixel_type, codec):
    import numpy as np
    import OpenImageIO as oiio

    with np.errstate(over="ignore"):  # a sun above 65504 becomes inf in half: the size test still holds
        x = pixels.astype(np.float16) if pixel_type == "half" else pixels
    writes, reads = [], []
    for _ in range(RUNS):
        spec = oiio.ImageSpec(x.shape[1], x.shape[0], x.shape[2], pixel_type)
        spec.attribute("DateTime", "1970:01:01 00:00:00")
        spec.attribute("compression", codec)
        t, c = time.perf_counter(), time.process_time()
        out = oiio.ImageOutput.create(str(path))
        out.open(str(path), spec)
        out.write_image(x)
        out.close()
        writes.append((time.perf_counter() - t, time.process_time() - c))
        t, c = time.perf_counter(), time.process_time()
        inp = oiio.ImageInput.open(str(path))
        back = inp.read_image(format="float")
        stored = inp.spec().get_string_attribute("compression")
        inp.close()
        reads.append((time.perf_counter() - t, time.process_time() - c))
    lossless = bool(np.array_equal(back[..., :3], x.astype(np.float32)))
    return min(writes), min(reads), path.stat().st_size, stored, lossless


def main():
    import numpy as np
    import OpenImageIO as oiio

    from bake.envmap import EnvMap
    from bake.layouts import cube
    from bake.resample import resample

    src = DATA / "latlong" / "empty_warehouse_01_1k.hdr"
    if not src.exists():
        print(f"bench_exr_compression: {src} absent (../shared/data): nothing measured")
        return
    inp = oiio.ImageInput.open(str(src))
    a = inp.read_image(format="float")[..., :3]
    inp.close()
    big = np.ascontiguousarray(np.repeat(np.repeat(a, 2, 0), 2, 1), np.float32)
    cube512 = resample(EnvMap("latlong", big[None]), "cube", 512)
    maps = {"512 cube hcross 2048x1536": cube.pack(cube512.data, "hcross"),
            "2048x1024 lat-long": resample(cube512, "latlong", 2048).data[0]}
    tmp = Path(tempfile.mkdtemp(prefix="bench-exr-"))
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores); best of {RUNS}; OpenImageIO {oiio.__version__}")
    print()
    print("| map | pixels | compression | stored as | MB | write wall s | write CPU s | read wall s | read CPU s | lossless |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---|")
    for name, px in maps.items():
        for pixel_type in ("half", "float"):
            for codec in CODECS:
                (ww, wc), (rw, rc), size, stored, lossless = write_read(tmp / "c.exr", px, pixel_type, codec)
                print(f"| {name} | {pixel_type} | {codec} | {stored} | {size / 1e6:.2f} | {ww:.3f} | {wc:.3f} | "
                      f"{rw:.3f} | {rc:.3f} | {lossless} |", flush=True)
    print()
    totals = {c: [0, 0.0] for c in ("zip", "piz")}
    panos = sorted((DATA / "latlong").glob("*_1k.hdr"))
    for p in panos:
        inp = oiio.ImageInput.open(str(p))
        px = np.ascontiguousarray(inp.read_image(format="float")[..., :3], np.float32)
        inp.close()
        for codec in totals:
            (_, wc), _, size, _, _ = write_read(tmp / "p.exr", px, "half", codec)
            totals[codec][0] += size
            totals[codec][1] += wc
    print(f"{len(panos)} 1k panoramas, half: " + "; ".join(f"{c} {s / 1e6:.2f} MB in {t:.3f} CPU s"
                                                        for c, (s, t) in totals.items()))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
