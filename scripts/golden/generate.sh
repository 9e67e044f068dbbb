#!/usr/bin/env bash
# Regenerates tests/golden/*.json.gz from the Python reference implementations
# (Gymnasium 1.2.2, dm_control 1.0.50, MuJoCo 3.17.0), then self-checks them.
#
#   scripts/golden/generate.sh                 # all tasks, then check.py
#   scripts/golden/generate.sh --tasks gym/Reacher-v4 dmc/cheetah-run
#   GOLDEN_SKIP_CHECK=1 scripts/golden/generate.sh
#
# Creates (once) a virtualenv at .deps/golden-venv and installs
# scripts/golden/requirements.txt into it; reinstalls when that file changes.
# Needs python3 (3.10-3.13) with venv, and PyPI. Run from anywhere.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/../.."

VENV=.deps/golden-venv
REQ=scripts/golden/requirements.txt
PYTHON=${PYTHON:-python3}

if [ ! -x "$VENV/bin/python" ]; then
  echo "creating $VENV" >&2
  "$PYTHON" -m venv "$VENV"
fi

stamp="$VENV/.golden-requirements.sha256"
want=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  echo "installing $REQ into $VENV" >&2
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$REQ"
  echo "$want" >"$stamp"
fi

# dm_control chooses an OpenGL backend at import; nothing here renders.
export MUJOCO_GL=disable
export PYTHONDONTWRITEBYTECODE=1

"$VENV/bin/python" scripts/golden/generate.py "$@"
if [ -z "${GOLDEN_SKIP_CHECK:-}" ]; then
  "$VENV/bin/python" scripts/golden/check.py
fi
