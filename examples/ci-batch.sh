#!/bin/sh
# CI batch example: bake every asset config in parallel, then one config over a folder of
# environments; a JSON report each; a non-zero exit (and the failures listed) if anything failed.
#
#   BAKE=bake OUT=out/ci ./ci-batch.sh
#
# Non-terminal output is plain lines; set LOG=json for JSON lines a CI log parser can read.
set -eu
cd "$(dirname "$0")"
BAKE=${BAKE:-bake}
OUT=${OUT:-out/ci}
LOG=${LOG:-plain}
CACHE=${BAKE_CACHE_DIR:-$PWD/$OUT/cache}

# 1. Many configs: all cores, keep going past a failure, summary table + JSON report.
status=0
$BAKE batch assets/*.toml --keep-going --out "$OUT/assets" --cache-dir "$CACHE/products" --log-format "$LOG" || status=$?

# 2. One config over a folder of environments (made here from procedural ones; in a real CI this is
#    the folder of HDRIs checked into the content repository).
mkdir -p "$OUT/envs"
for spec in sky axes direction; do
  [ -f "$OUT/envs/$spec.exr" ] || $BAKE convert "procedural:$spec:size=64" "$OUT/envs/$spec.exr" --to latlong --size 64
done
$BAKE batch --envs "$OUT/envs" --config assets/sky.toml --keep-going --out "$OUT/per-env" \
  --cache-dir "$CACHE/products" --log-format "$LOG" || status=$?

echo "reports: $OUT/assets/batch-report.json $OUT/per-env/batch-report.json"
exit $status
