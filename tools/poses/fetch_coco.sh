#!/usr/bin/env bash
# Fetches the COCO 2017 person-keypoint labels (YOLO-pose text files, as
# republished in a public GitHub repository at a pinned commit) and lifts them
# to 3D poses with `densebody poses lift-coco` (docs/poses.md):
#   data/poses/coco_labels/{train2017,val2017}/*.txt   the labels
#   data/poses/coco/{train,val}/*.bvh + manifest.json   the lifted pose corpus
#
# Usage: tools/poses/fetch_coco.sh [--git GITDIR] [--labels DIR] [--out DIR]
#                                  [--densebody BIN] [-- LIFT-ARGS]
#   --git GITDIR   an existing copy (clone or bare mirror) holding the pinned
#                  commit, instead of cloning the repository
#   --labels DIR   where the labels go (default data/poses/coco_labels)
#   --out DIR      the lifted corpus (default data/poses/coco)
#   --densebody    the binary (default target/release/densebody)
#   -- LIFT-ARGS   passed to `densebody poses lift-coco` (e.g. --limit 500)
# The labels are COCO's annotations (CC BY 4.0, the COCO Consortium); the
# lifted poses carry that attribution in their NOTICE.txt. The repository's own
# code (GPL-3.0) is not used; only its label text files are read.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
repo="Jar-17/yolov7_for_baseball"
commit="3b2e46c436e3a382cc6ef056f13dff551918ebe0"
git_dir=""
labels="$root/data/poses/coco_labels"
out="$root/data/poses/coco"
bin="$root/target/release/densebody"
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --git) git_dir="$2"; shift 2 ;;
    --labels) labels="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --densebody) bin="$2"; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
    *) echo "fetch_coco.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ ! -x "$bin" ]; then
  echo "fetch_coco.sh: $bin not found (cargo build --release -p densebody-cli)" >&2
  exit 2
fi

if [ ! -f "$labels/SOURCE.txt" ]; then
  if [ -z "$git_dir" ]; then
    git_dir="$root/data/poses/src/coco-labels"
    if [ ! -d "$git_dir" ]; then
      mkdir -p "$(dirname "$git_dir")"
      git clone -q --bare --filter=blob:none "https://github.com/$repo" "$git_dir.tmp"
      mv "$git_dir.tmp" "$git_dir"
    fi
  fi
  if ! git -C "$git_dir" cat-file -e "$commit^{commit}" 2>/dev/null; then
    git -C "$git_dir" fetch -q origin "$commit"
  fi
  tmp="$labels.tmp"
  rm -rf "$tmp"
  mkdir -p "$tmp"
  # Only the two label folders; nothing else of the repository is extracted.
  git -C "$git_dir" archive "$commit" labels/train2017 labels/val2017 | tar -x -C "$tmp"
  mv "$tmp/labels/train2017" "$tmp/labels/val2017" "$tmp/"
  rmdir "$tmp/labels"
  n_train=$(find "$tmp/train2017" -name '*.txt' | wc -l)
  n_val=$(find "$tmp/val2017" -name '*.txt' | wc -l)
  printf 'COCO 2017 person keypoints (CC BY 4.0, the COCO Consortium), YOLO-pose labels\nfrom https://github.com/%s at %s: %s train2017 and %s val2017 files.\n' \
    "$repo" "$commit" "$n_train" "$n_val" > "$tmp/SOURCE.txt"
  rm -rf "$labels"
  mv "$tmp" "$labels"
fi
cat "$labels/SOURCE.txt"
"$bin" poses lift-coco "$labels" -o "$out" "${extra[@]}"
cp "$labels/SOURCE.txt" "$out/SOURCE.txt"
