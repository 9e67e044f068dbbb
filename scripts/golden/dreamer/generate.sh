#!/usr/bin/env bash
# Regenerates tests/golden/dreamer/*.json from the reference implementation
# of the paper (indylab/DelayedDreamer, a JAX fork of DreamerV3), run on CPU.
#
#   scripts/golden/dreamer/generate.sh PATH/TO/DelayedDreamer
#
# The repository does not contain the reference: point the script at a
# checkout of it (the files in tests/golden/dreamer/ came from commit
# d30b2b5d44ea6b9ab943f37b5b1758ada1c20c21). Creates (once) a virtualenv at
# .deps/dreamer-golden-venv with scripts/golden/dreamer/requirements.txt and
# reinstalls when that file changes. Needs python3 (3.10 or 3.11) with venv,
# and PyPI. CI does not run this: the golden files are committed.
set -euo pipefail

if [ $# -ne 1 ]; then
  echo "usage: $0 PATH/TO/DelayedDreamer" >&2
  exit 2
fi
reference=$(cd "$1" && pwd)
cd "$(dirname "${BASH_SOURCE[0]}")/../../.."

VENV=.deps/dreamer-golden-venv
source scripts/golden/venv.sh
ensure_venv "$VENV" scripts/golden/dreamer/requirements.txt

if [ -d "$reference/.git" ]; then
  echo "reference at commit $(git -C "$reference" rev-parse HEAD)" >&2
fi
"$VENV/bin/python" scripts/golden/dreamer/generate.py "$reference" tests/golden/dreamer
