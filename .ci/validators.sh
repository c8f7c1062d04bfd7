#!/usr/bin/env bash
# Set up the independent texture / glTF readers (../shared/validators) for tests/test_validators.py.
# Idempotent; ~1.5 min on a fresh 2-core machine, seconds when already installed.
# Without them, tests/test_validators.py skips. KTX-Software's `ktx` is used only if already present
# ($KTX_BIN, PATH or $VALIDATORS_HOME/bin/ktx); it is never built or downloaded here.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SETUP="$ROOT/../shared/validators/setup_validators.sh"
VH="${VALIDATORS_HOME:-$HOME/.cache/ibl-validators}"
if [ ! -x "$SETUP" ]; then
  echo "validators: $SETUP not found; tests/test_validators.py will skip" >&2
  exit 0
fi
if [ -x "$VH/bin/texinfo" ] && [ -x "$VH/bin/ddsdecode" ] && [ -d "$VH/node/node_modules/ktx-parse" ] \
   && [ -x "$VH/venv/bin/python" ]; then
  echo "validators: already set up in $VH"
  exit 0
fi
cd "$ROOT"
"$SETUP" "$@"
