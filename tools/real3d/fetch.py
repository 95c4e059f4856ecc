#!/usr/bin/env python3
"""Fetches the real-photo 3D benchmark: photos with motion-capture joints.

The photos are the test-data samples of the open-source pose project mmpose
(Apache-2.0 code; the frames come from Human3.6M and MPI-INF-3DHP, whose licences
forbid redistribution, so they are fetched, never committed). For each photo it
writes the 12 limb joints (camera frame, metres: x right, y down, z forward),
their 2D positions (photo pixels) and the person's box into one manifest that
`densebody eval --real DIR` reads (format in docs/evaluation.md).

usage: tools/real3d/fetch.py -o DIR [--mmpose-git GIT_DIR]

--mmpose-git names a local clone (bare or not) of github.com/open-mmlab/mmpose
holding commit PINNED; without it the script clones that commit with git
(needs network access to github.com). Reading the .npz files needs numpy
(tools/real3d/requirements.txt); no pickle is ever loaded.
"""
import argparse
import io
import json
import os
import subprocess
import sys
import tempfile

REPO_URL = "https://github.com/open-mmlab/mmpose"
PINNED = "759b39c13fea6ba094afc1fa932f51dc1b11cbf9"

# The limb joints of the benchmark, by our (SMPL-style) names.
LIMBS = ["left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
         "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
         "right_ankle"]

# Index of each limb joint in the two datasets' 17-joint orders (mmpose's
# configs/_base_/datasets/h36m.py and mpi_inf_3dhp.py). Human3.6M's "foot" is
# the ankle marker.
H36M = {"root": 0, "right_hip": 1, "right_knee": 2, "right_ankle": 3, "left_hip": 4,
        "left_knee": 5, "left_ankle": 6, "spine": 7, "thorax": 8, "neck": 9, "head": 10,
        "left_shoulder": 11, "left_elbow": 12, "left_wrist": 13, "right_shoulder": 14,
        "right_elbow": 15, "right_wrist": 16}
MPI_INF_3DHP = {"head_top": 0, "neck": 1, "right_shoulder": 2, "right_elbow": 3,
                "right_wrist": 4, "left_shoulder": 5, "left_elbow": 6, "left_wrist": 7,
                "right_hip": 8, "right_knee": 9, "right_ankle": 10, "left_hip": 11,
                "left_knee": 12, "left_ankle": 13, "root": 14, "spine": 15, "head": 16}

# (annotation file, dataset, joint order, folder of the photos inside the repo)
SOURCES = [
    ("tests/data/h36m/test_h36m_body3d.npz", "h36m", H36M, "tests/data/h36m"),
    ("tests/data/mpi_inf_3dhp/test_3dhp_train.npz", "mpi_inf_3dhp", MPI_INF_3DHP,
     "tests/data/mpi_inf_3dhp"),
    ("tests/data/mpi_inf_3dhp/test_3dhp_test.npz", "mpi_inf_3dhp", MPI_INF_3DHP,
     "tests/data/mpi_inf_3dhp"),
]


def git_show(git_dir, path):
    out = subprocess.run(["git", "--git-dir", git_dir, "show", f"{PINNED}:{path}"],
                         capture_output=True)
    if out.returncode != 0:
        sys.exit(f"error: {git_dir}: cannot read {path} at {PINNED}: "
                 f"{out.stderr.decode(errors='replace').strip()}")
    return out.stdout


def git_dir_of(path):
    """The git directory of a bare or non-bare clone."""
    dot_git = os.path.join(path, ".git")
    return dot_git if os.path.isdir(dot_git) else path


def clone(tmp):
    dest = os.path.join(tmp, "mmpose")
    for cmd in (["git", "init", "-q", "--bare", dest],
                ["git", "--git-dir", dest, "fetch", "-q", "--depth", "1", "--filter=blob:limit=4m",
                 REPO_URL, PINNED]):
        if subprocess.run(cmd).returncode != 0:
            sys.exit(f"error: {' '.join(cmd)} failed (is github.com reachable? "
                     "else pass --mmpose-git with a local clone)")
    return dest


def subject_of(dataset, name):
    base = os.path.basename(name)
    if dataset == "h36m":
        return base.split("_")[0]
    return base.split("_")[0]  # S4, S8, TS1, TS2


def convert(git_dir, out_dir):
    import numpy as np

    photos = []
    for npz_path, dataset, order, folder in SOURCES:
        data = np.load(io.BytesIO(git_show(git_dir, npz_path)), allow_pickle=False)
        names, joints3d, joints2d = data["imgname"], data["S"], data["part"]
        if joints3d.shape[1:] != (17, 4) or joints2d.shape[1:] != (17, 3):
            sys.exit(f"error: {npz_path}: expected 17 joints, got {joints3d.shape} / {joints2d.shape}")
        for name, s, p in zip(names, joints3d, joints2d):
            name = str(name)
            image_path = f"{folder}/{name}"
            image = git_show(git_dir, image_path)
            local = os.path.join(dataset, os.path.basename(name))
            os.makedirs(os.path.join(out_dir, dataset), exist_ok=True)
            with open(os.path.join(out_dir, local), "wb") as f:
                f.write(image)
            xy = p[:, :2]
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            photos.append({
                "file": local,
                "dataset": dataset,
                "subject": subject_of(dataset, name),
                "source": f"{REPO_URL}/blob/{PINNED}/{image_path}",
                # Camera frame, metres (the .npz stores millimetres / 1000 already).
                "joints_3d": {j: [round(float(v), 5) for v in s[order[j], :3]] for j in LIMBS},
                "joints_2d": {j: [round(float(v), 2) for v in p[order[j], :2]] for j in LIMBS},
                # The box of all 17 joints: it picks the person among those found.
                "person_box": [round(float(v), 1) for v in (lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1])],
            })
    manifest = {
        "format": "densebody-real3d-v1",
        "joints": LIMBS,
        "frame": "camera: x right, y down, z forward, metres; joints_2d in photo pixels",
        "source": {"repository": REPO_URL, "commit": PINNED,
                   "licence": "mmpose code Apache-2.0; the frames and joints are from Human3.6M and "
                              "MPI-INF-3DHP, whose licences forbid redistribution: do not commit them"},
        "photos": photos,
    }
    tmp = os.path.join(out_dir, "real3d.json.tmp")
    with open(tmp, "w") as f:
        json.dump(manifest, f, indent=1)
    os.replace(tmp, os.path.join(out_dir, "real3d.json"))
    print(f"wrote {len(photos)} photos to {out_dir}/real3d.json")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out", required=True, help="output folder")
    ap.add_argument("--mmpose-git", help="local clone of mmpose holding the pinned commit")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        git_dir = git_dir_of(args.mmpose_git) if args.mmpose_git else clone(tmp)
        convert(git_dir, args.out)


if __name__ == "__main__":
    main()
