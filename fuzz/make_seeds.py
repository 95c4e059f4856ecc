#!/usr/bin/env python3
"""Writes the small seed corpus of each fuzz target into fuzz/corpus/<target>/.

Needs numpy (tools/.venv-usd/bin/python has it) for the .npz/.pkl seeds; the photo
seeds are made by the PNG/JPEG writers of `zlib`-only code below plus the committed
CMYK sample. Run from the repository root: tools/.venv-usd/bin/python fuzz/make_seeds.py
"""

import io
import os
import pickle
import struct
import zlib

import numpy as np

ROOT = os.path.dirname(os.path.abspath(__file__))


def out(target, name, data):
    d = os.path.join(ROOT, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def png(w, h, color_type=2, depth=8):
    ch = {0: 1, 2: 3, 4: 2, 6: 4}[color_type] * (depth // 8)
    raw = b"".join(b"\x00" + bytes((x * 37 + y * 11) % 256 for x in range(w * ch)) for y in range(h))

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, color_type, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


# photo: 12 bytes of crop box, then the image
box = struct.pack("<6h", 4, 4, 3, 0, 0, 0)
out("photo", "rgb8.png", box + png(8, 6))
out("photo", "grey16.png", box + png(5, 5, 0, 16))
out("photo", "rgba.png", box + png(4, 7, 6))
out("photo", "cmyk.jpg", box + open(os.path.join(ROOT, "..", "tests", "corpus", "cmyk.jpg"), "rb").read())

# npz: a tiny SMPL-like file
buf = io.BytesIO()
np.savez(buf, v_template=np.zeros((4, 3)), f=np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
         shapedirs=np.zeros((4, 3, 2)), weights=np.full((4, 2), 0.5), kintree_table=np.array([[4294967295, 0], [0, 1]], dtype=np.int64),
         J_regressor=np.full((2, 4), 0.25), posedirs=np.zeros((4, 3, 9)))
out("npz", "tiny_smpl.npz", buf.getvalue())
buf = io.BytesIO()
np.savez_compressed(buf, v_template=np.zeros((3, 3), dtype=np.float32))
out("npz", "compressed.npz", buf.getvalue())

# pkl: the same as a pickle (protocols 2 and 4)
d = {"v_template": np.zeros((4, 3)), "f": np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
     "shapedirs": np.zeros((4, 3, 2)), "weights": np.full((4, 2), 0.5),
     "kintree_table": np.array([[4294967295, 0], [0, 1]], dtype=np.int64), "J_regressor": np.full((2, 4), 0.25)}
out("pkl", "tiny_smpl_p2.pkl", pickle.dumps(d, protocol=2))
out("pkl", "tiny_smpl_p4.pkl", pickle.dumps(d, protocol=4))

# obj
out("obj", "quad.obj", b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
out("obj", "normals.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")

# bvh: the head of a CMU clip if installed, else a small one
cmu = "/usr/share/assimp/models/BVH/01_01.bvh"
if os.path.exists(cmu):
    text = open(cmu, "rb").read()
    cut = text.index(b"Frame Time:")
    head, frames = text[:cut], text[cut:].split(b"\n")
    out("bvh", "cmu_3frames.bvh", head.replace(b"Frames: 2751", b"Frames: 3") + b"\n".join(frames[:4]) + b"\n")
out("bvh", "two_joints.bvh", b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Spine\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.033333\n0 0 0 0 0 0 10 0 0\n0 1 0 5 5 5 0 20 0\n")

# safetensors: a minimal header with a densebody metadata entry and one tensor
header = b'{"__metadata__":{"densebody":"{\\"format\\":1,\\"name\\":\\"x\\"}"},"template":{"dtype":"F32","shape":[1,3],"data_offsets":[0,12]}}'
out("safetensors", "tiny.safetensors", struct.pack("<Q", len(header)) + header + b"\0" * 12)
out("safetensors", "header_json.txt", header)

# resample: floats
out("resample", "zeros", b"\0" * 64)
out("resample", "specials", struct.pack("<8f", float("nan"), float("inf"), -float("inf"), 1e38, -1e-38, 0.5, -0.5, 1.0))
print("seeds written under", os.path.join(ROOT, "corpus"))
