#!/usr/bin/env bash
# The project's test command (README): installs the external checkers
# (Khronos glTF-Validator, usd-core, Blender's bpy) into git-ignored folders
# under tools/, then runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup-validators.sh
cargo test --release --workspace
