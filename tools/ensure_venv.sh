#!/usr/bin/env bash
# Create .venv from requirements.txt and install every package under src/ (editable), when missing
# or when requirements.txt / a setup.py / a setup.cfg changed since the last install. Sourced by
# ./run and ./test.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo/.venv"
stamp="$venv/.installed"
python="${PYTHON:-python3}"

want="$(cat "$repo/requirements.txt" "$repo"/src/*/setup.py "$repo"/src/*/setup.cfg | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; then
  exit 0
fi

if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating $venv with $("$python" --version 2>&1)" >&2
  "$python" -m venv "$venv"
fi
echo "[setup] installing pinned requirements (requirements.txt)" >&2
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$repo/requirements.txt" 2> >(grep -v "is ignored: it is neither" >&2)
echo "[setup] installing workspace packages from src/ (editable)" >&2
args=()
for pkg in "$repo"/src/*/; do args+=(-e "$pkg"); done
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-build-isolation --no-deps "${args[@]}" 2> >(grep -v "is ignored: it is neither" >&2)
echo "$want" > "$stamp"
echo "[setup] .venv ready" >&2
