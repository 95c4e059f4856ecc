#!/usr/bin/env bash
# Python lint (.ci/run): ruff over tools/ and blender_addon/, with the repository's
# ruff.toml. Installs the pinned ruff into the git-ignored tools/.venv-ruff first
# (idempotent, like tools/setup-validators.sh).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(dirname "$here")"
RUFF_VERSION="0.17.5"
PYTHON="${PYTHON:-python3}"
venv="$here/.venv-ruff"

if ! { [ -x "$venv/bin/ruff" ] && [ "$("$venv/bin/ruff" --version)" = "ruff $RUFF_VERSION" ]; }; then
  printf '[lint-python] creating tools/.venv-ruff with ruff==%s\n' "$RUFF_VERSION" >&2
  "$PYTHON" -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet "ruff==$RUFF_VERSION"
fi
cd "$root"
"$venv/bin/ruff" check --no-cache tools blender_addon
