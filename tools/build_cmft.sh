#!/usr/bin/env bash
# Build cmft (github.com/dariomanesku/cmft, the C++ cubemap filtering tool issue 20 compares bake
# with) into a folder outside the repo, for bench/bench_process.py and bench/bench_worker_server.py.
# Benchmarks only: no test and no .ci step uses it.
#
#   tools/build_cmft.sh                 build (or reuse) and print the binary's path
#   tools/build_cmft.sh --force         rebuild even if the binary exists
#
# Source, first found:
#   CMFT_SRC=DIR        a checked-out cmft tree (e.g. a `git clone`)
#   CMFT_GIT_DIR=DIR    a cmft git directory (bare or not); HEAD is extracted
#   /work/.mirror/dariomanesku+cmft/repo   (the snapshot the team's `fetch github:dariomanesku/cmft` makes)
#   ./cmft.git, ../cmft/.git
# Output: ${CMFT_OUT:-<bake's cache folder>/peers/cmft}/cmft (the cache folder: $BAKE_CACHE_DIR, else
# $XDG_CACHE_HOME/bake, else ~/.cache/bake, as bake.runtime.cache_dir()), plus BUILD_INFO
# (commit, compiler, flags). The benches find it there, or through BAKE_CMFT=/path/to/cmft.
#
# Since cmft's "Major refactor. Removed all dependencies." (2016) it needs only its own src/,
# include/ and dependency/stb/stb_image.h (and dependency/CL, OpenCL headers; OpenCL itself is
# loaded at run time with dlopen, absent here, so cmft filters on the CPU). Upstream builds with
# GENIE (`make linux-release64`); this script compiles the same seven .cpp files with the flags
# GENIE's release64 gmake project uses (scripts/toolchain.lua: -O3 -m64 -std=c++11 -msse2
# -mfpmath=sse -fno-rtti -fno-exceptions, -ldl -lpthread -lrt, --gc-sections), without -g, then
# strips, as upstream does. CMFT_CXXFLAGS replaces the optimisation flags (e.g. "-O3 -march=native").
set -euo pipefail

force=0
case "${1:-}" in
  --force) force=1 ;;
  "") ;;
  *) echo "error: build_cmft.sh: unknown option '$1' (expected --force or nothing)" >&2; exit 2 ;;
esac

cache="${BAKE_CACHE_DIR:-${XDG_CACHE_HOME:+$XDG_CACHE_HOME/bake}}"  # bake.runtime.cache_dir()
out="${CMFT_OUT:-${cache:-$HOME/.cache/bake}/peers/cmft}"
bin="$out/cmft"
if [[ $force == 0 && -x "$bin" ]]; then
  echo "$bin"
  exit 0
fi

CXX="${CXX:-g++}"
command -v "$CXX" >/dev/null || { echo "error: build_cmft.sh: no C++ compiler '$CXX' (expected g++ or CXX=...)" >&2; exit 1; }
opt="${CMFT_CXXFLAGS:--O3 -m64 -msse2 -mfpmath=sse}"
flags="$opt -std=c++11 -fno-rtti -fno-exceptions -D__STDC_LIMIT_MACROS -D__STDC_FORMAT_MACROS -D__STDC_CONSTANT_MACROS -w"

work="$(mktemp -d "${TMPDIR:-/tmp}/build-cmft.XXXXXX")"
trap 'rm -rf "$work"' EXIT

# --- the source tree --------------------------------------------------------------------------
need=(src include dependency/stb dependency/CL)
commit=unknown
if [[ -n "${CMFT_SRC:-}" ]]; then
  [[ -f "$CMFT_SRC/src/main.cpp" ]] || { echo "error: build_cmft.sh: $CMFT_SRC: not a cmft tree (expected src/main.cpp)" >&2; exit 1; }
  src="$CMFT_SRC"
  commit="$(git -C "$src" rev-parse HEAD 2>/dev/null || echo unknown)"
else
  gitdir=""
  for g in "${CMFT_GIT_DIR:-}" /work/.mirror/dariomanesku+cmft/repo ./cmft.git ../cmft/.git; do
    if [[ -n "$g" ]] && git --git-dir="$g" rev-parse --verify -q HEAD >/dev/null 2>&1; then gitdir="$g"; break; fi
  done
  if [[ -z "$gitdir" ]]; then
    echo "error: build_cmft.sh: no cmft source (expected CMFT_SRC=DIR, CMFT_GIT_DIR=DIR, or a snapshot at" \
         "/work/.mirror/dariomanesku+cmft/repo: git clone https://github.com/dariomanesku/cmft)" >&2
    exit 1
  fi
  commit="$(git --git-dir="$gitdir" rev-parse HEAD)"
  src="$work/cmft"
  # file by file (not `git archive`): a snapshot may lack blobs the build does not need (the
  # mirror here lacks runtime/okretnica.tga, a sample image), and archive stops at the first one.
  git --git-dir="$gitdir" ls-tree -r HEAD -- "${need[@]}" | while read -r _mode type sha path; do
    [[ $type == blob ]] || continue
    mkdir -p "$src/$(dirname "$path")"
    git --git-dir="$gitdir" cat-file blob "$sha" >"$src/$path" \
      || { echo "error: build_cmft.sh: $gitdir: blob of $path missing (expected a complete src/ include/ dependency/stb/)" >&2; exit 1; }
  done
fi
[[ -f "$src/src/main.cpp" && -f "$src/dependency/stb/stb_image.h" ]] \
  || { echo "error: build_cmft.sh: $src: incomplete cmft tree (expected src/main.cpp and dependency/stb/stb_image.h)" >&2; exit 1; }

# --- compile (the same files GENIE's cmft_cli project lists: src/**.cpp) ----------------------
inc=(-I"$src/dependency" -I"$src/src/cmft" -I"$src/src" -I"$src/include")
mapfile -t cpps < <(cd "$src" && find src -name '*.cpp' | sort)
jobs="${BUILD_JOBS:-$(nproc 2>/dev/null || echo 2)}"
echo "build_cmft: $CXX $flags (${#cpps[@]} files, $jobs at a time), commit $commit" >&2
t0=$(date +%s)
export CXX flags src work
printf '%s\n' "${cpps[@]}" | xargs -P "$jobs" -I{} sh -c \
  'o="$work/obj/$(echo {} | tr / _).o"; mkdir -p "$work/obj"; $CXX $flags '"${inc[*]}"' -c "$src/{}" -o "$o"' \
  || { echo "error: build_cmft.sh: compiling cmft failed (see the compiler's message above)" >&2; exit 1; }
$CXX $opt -o "$work/cmft.bin" "$work"/obj/*.o -Wl,--gc-sections -lrt -ldl -lpthread \
  || { echo "error: build_cmft.sh: linking cmft failed (see above)" >&2; exit 1; }
strip "$work/cmft.bin" 2>/dev/null || true
"$work/cmft.bin" --help >/dev/null 2>&1 || { echo "error: build_cmft.sh: the built cmft does not run (--help failed)" >&2; exit 1; }
mkdir -p "$out" && mv -f "$work/cmft.bin" "$bin.tmp" && mv -f "$bin.tmp" "$bin"
cat >"$out/BUILD_INFO" <<EOF
source: https://github.com/dariomanesku/cmft
commit: $commit
compiler: $($CXX --version | head -1)
compile: $CXX $flags ${inc[*]//$src\//<cmft>/} -c <file>
link: $CXX $opt -Wl,--gc-sections -lrt -ldl -lpthread; strip
files: ${cpps[*]}
built: $(date -u +%Y-%m-%dT%H:%M:%SZ) in $(( $(date +%s) - t0 )) s on $(uname -m), $(nproc) cores
EOF
echo "$bin"
