#!/usr/bin/env bash
# Installs the external checkers the export tests call (idempotent):
#   tools/validators/node_modules  Khronos glTF-Validator (npm ci, pinned by package-lock.json)
#   tools/.venv-usd                usd-core (Pixar OpenUSD), for UsdValidation + UsdSkel
#   tools/.venv-bpy                bpy 5.0.1 (Blender as a Python module; Python 3.11 only)
# Also needs Debian's assimp-testmodels for the CMU BVH clip (apt, not done here
# unless run as root with DENSEBODY_SETUP_APT=1).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
USD_CORE_VERSION="${USD_CORE_VERSION:-26.11}"
BPY_VERSION="5.0.1"
PY311="${PYTHON311:-python3.11}"

log() { printf '[setup-validators] %s\n' "$*" >&2; }

# 1. glTF-Validator
if [ -f "$here/validators/node_modules/gltf-validator/package.json" ] &&
   grep -q '"version": "2.0.0-dev.3.10"' "$here/validators/node_modules/gltf-validator/package.json"; then
  log "gltf-validator already installed"
else
  log "installing gltf-validator (npm ci)"
  (cd "$here/validators" && npm ci --no-audit --no-fund)
fi

# 2. usd-core venv
if [ -x "$here/.venv-usd/bin/python" ] &&
   "$here/.venv-usd/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('usd-core') != '$USD_CORE_VERSION')" 2>/dev/null; then
  log "usd-core $USD_CORE_VERSION already installed"
else
  log "creating tools/.venv-usd with usd-core==$USD_CORE_VERSION"
  "$PY311" -m venv "$here/.venv-usd"
  "$here/.venv-usd/bin/python" -m pip install --quiet --upgrade pip
  "$here/.venv-usd/bin/python" -m pip install --quiet "usd-core==$USD_CORE_VERSION" "numpy<3"
fi

# 3. bpy venv (its own: bpy pins numpy<2 and needs Python 3.11 exactly)
if [ -x "$here/.venv-bpy/bin/python" ] &&
   "$here/.venv-bpy/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('bpy') != '$BPY_VERSION')" 2>/dev/null; then
  log "bpy $BPY_VERSION already installed"
else
  log "creating tools/.venv-bpy with bpy==$BPY_VERSION (374 MB download)"
  "$PY311" -m venv "$here/.venv-bpy"
  "$here/.venv-bpy/bin/python" -m pip install --quiet --upgrade pip
  "$here/.venv-bpy/bin/python" -m pip install --quiet "bpy==$BPY_VERSION"
fi

# 4. CMU motion clip (optional apt step)
if [ -f /usr/share/assimp/models/BVH/01_01.bvh ]; then
  log "assimp-testmodels present"
elif [ "${DENSEBODY_SETUP_APT:-0}" = 1 ]; then
  log "installing assimp-testmodels (apt)"
  apt-get install -y assimp-testmodels
else
  log "note: /usr/share/assimp/models/BVH/01_01.bvh missing; install with: apt-get install -y assimp-testmodels"
fi
log "done"
