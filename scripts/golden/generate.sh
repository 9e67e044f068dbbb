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
source scripts/golden/venv.sh
ensure_venv "$VENV" scripts/golden/requirements.txt

# dm_control chooses an OpenGL backend at import; nothing here renders.
export MUJOCO_GL=disable
export PYTHONDONTWRITEBYTECODE=1

"$VENV/bin/python" scripts/golden/generate.py "$@"
if [ -z "${GOLDEN_SKIP_CHECK:-}" ]; then
  "$VENV/bin/python" scripts/golden/check.py
fi
