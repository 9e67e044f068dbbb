# Sourced by the golden-file generators: `ensure_venv VENV REQUIREMENTS`
# creates the virtualenv VENV (once, with $PYTHON or python3) and installs
# REQUIREMENTS into it, again whenever that file changes.
ensure_venv() {
  local venv=$1 req=$2
  if [ ! -x "$venv/bin/python" ]; then
    echo "creating $venv" >&2
    "${PYTHON:-python3}" -m venv "$venv"
  fi
  local stamp="$venv/.golden-requirements.sha256" want
  want=$(sha256sum "$req" | cut -d' ' -f1)
  if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
    echo "installing $req into $venv" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
    echo "$want" >"$stamp"
  fi
}
