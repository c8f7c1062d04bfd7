"""The peer tools the benches run beside bake as whole processes (docs/peers.md): where cmft's
binary is, and its command lines. Not a benchmark itself (no bench_ prefix: `make bench` skips it)."""

import os
import shutil
from pathlib import Path


def find_cmft():
    """cmft's binary: $BAKE_CMFT (an error if it is not an executable file), else the folder
    tools/build_cmft.sh builds into (bake's cache folder, as bake.runtime.cache_dir(), /peers/cmft),
    else `cmft` on the PATH, else None."""
    env = os.environ.get("BAKE_CMFT")
    if env:
        if not (os.path.isfile(env) and os.access(env, os.X_OK)):
            raise SystemExit(f"error: {env}: BAKE_CMFT is not an executable file (expected cmft's binary, "
                             "see tools/build_cmft.sh)")
        return env
    if os.environ.get("BAKE_CACHE_DIR"):
        root = Path(os.environ["BAKE_CACHE_DIR"])
    elif os.environ.get("XDG_CACHE_HOME"):
        root = Path(os.environ["XDG_CACHE_HOME"]) / "bake"
    else:
        root = Path.home() / ".cache" / "bake"
    built = root / "peers" / "cmft" / "cmft"
    if built.is_file() and os.access(built, os.X_OK):
        return str(built)
    return shutil.which("cmft")


def cmft_argv(cmft, src, out, *, filter_="none", face=0, params=None):
    """One cmft command line (cmft's README / --help spellings): `out` is the name without its
    extension (cmft appends it); --silent, as cmft prints progress lines otherwise."""
    argv = [cmft, "--silent", "--input", str(src), "--filter", filter_]
    if face:
        argv += ["--dstFaceSize", str(face)]
    argv += ["--outputNum", "1", "--output0", str(out)]
    if params:
        argv += ["--output0params", params]
    return argv


def cmft_commit(cmft):
    """'commit abcdef1' from the BUILD_INFO tools/build_cmft.sh writes beside the binary."""
    info = Path(cmft).parent / "BUILD_INFO"
    if info.is_file():
        for line in info.read_text().splitlines():
            if line.startswith("commit: "):
                return "commit " + line.split(": ", 1)[1][:7]
    return "not built by tools/build_cmft.sh"
