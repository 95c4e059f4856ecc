#!/usr/bin/env bash
# Fetches the five public republications of CMU motion capture at their pinned
# commits and converts them into the pose corpus (docs/poses.md):
#   data/poses/cmu/{train,val,test}/*.bvh + manifest.json
#
# Usage: tools/poses/fetch_cmu.sh [--src DIR] [--out DIR] [NAME=GITDIR ...] [-- ARGS]
#   --src DIR     where the repositories are cloned (default data/poses/src)
#   --out DIR     the corpus (default data/poses/cmu)
#   NAME=GITDIR   use an existing copy (a clone, or a bare mirror) holding the
#                 pinned commit instead of cloning NAME (names: --list-sources)
#   -- ARGS       passed to tools/poses/cmu_corpus.py (e.g. --threshold-cm 3)
# Needs git, network access to github.com for what is not given, python3 and
# numpy (if missing, a venv tools/.venv-poses is made from requirements.txt).
# The converted clips are CMU data: never commit or redistribute them.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
src="$root/data/poses/src"
out="$root/data/poses/cmu"
declare -A given=()
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --src) src="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *=*) given["${1%%=*}"]="${1#*=}"; shift ;;
    *) echo "fetch_cmu.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done

py="${PYTHON:-python3}"
if ! "$py" -c 'import numpy' 2>/dev/null; then
  venv="$root/tools/.venv-poses"
  if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q -r "$here/requirements.txt"
  fi
  py="$venv/bin/python"
fi

args=()
while read -r name repo commit; do
  dir="${given[$name]:-}"
  if [ -z "$dir" ]; then
    dir="$src/$name"
    if [ ! -d "$dir" ]; then
      mkdir -p "$src"
      git clone -q --no-checkout "https://github.com/$repo" "$dir.tmp"
      mv "$dir.tmp" "$dir"
    fi
    if ! git -C "$dir" cat-file -e "$commit^{commit}" 2>/dev/null; then
      git -C "$dir" fetch -q origin "$commit"
    fi
  fi
  args+=(--source "$name=$dir")
done < <("$py" "$here/cmu_corpus.py" --list-sources)

"$py" "$here/cmu_corpus.py" --out "$out" "${args[@]}" "${extra[@]}"
echo "corpus: $out (manifest.json; CMU data, do not commit)" >&2
