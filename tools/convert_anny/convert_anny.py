#!/usr/bin/env python3
"""Converts PyPI anny 0.6.2 into the densebody body-model asset (docs/formats.md).

Run from the repository root (see README.md):
    python tools/convert_anny/convert_anny.py
writes assets/body/anny_body.safetensors, the golden fixtures
crates/densebody-body/tests/fixtures/anny_golden.safetensors and a JSON report.
Seeded and deterministic; never touches anny's smpl/smplx code paths.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import anny_source as src  # noqa: E402
import fixtures as fx  # noqa: E402
import mesh_data as md  # noqa: E402
import rigs as rg  # noqa: E402
from pca import ShapePca, regress_points  # noqa: E402

log = logging.getLogger("convert_anny")
MAX_ASSET_BYTES = 10 * 1024 * 1024
FIXTURE_RIGS = ["mixamo", "body", "default", "game_engine", "cmu_mb"]


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("assets/body/anny_body.safetensors"))
    p.add_argument("--fixtures", type=Path, default=Path("crates/densebody-body/tests/fixtures/anny_golden.safetensors"))
    p.add_argument("--report", type=Path, default=Path("tools/convert_anny/conversion_report.json"))
    p.add_argument("--k", type=int, default=32, help="shape directions kept (>= 16)")
    p.add_argument("--n-train", type=int, default=4000)
    p.add_argument("--n-test", type=int, default=1000)
    p.add_argument("--seed", type=int, default=20251)
    p.add_argument("--child-fraction", type=float, default=0.13)
    p.add_argument("--uniform-fraction", type=float, default=0.30)
    return p.parse_args()


def write_atomic(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def mm_stats(err_m: np.ndarray) -> dict:
    return {"mean_mm": round(float(err_m.mean()) * 1e3, 4), "max_mm": round(float(err_m.max()) * 1e3, 4)}


def main() -> int:
    args = parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    torch.set_num_threads(2)
    t0 = time.time()
    import anny

    if anny.__version__ != "0.6.2":
        raise SystemExit(f"needs anny 0.6.2, found {anny.__version__}")
    report: dict = {"anny_version": anny.__version__, "seed": args.seed}

    log.info("building anny models for %s", list(src.RIG_SPECS))
    models = src.load_models()
    ref = models["default"]
    parts = {name: src.linear_parts(m) for name, m in models.items()}

    # --- shape population and PCA --------------------------------------------------
    pheno_train = src.sample_phenotypes(ref, args.n_train, args.seed, args.child_fraction, args.uniform_fraction)
    pheno_test = src.sample_phenotypes(ref, args.n_test, args.seed + 1, args.child_fraction, args.uniform_fraction)
    coeffs = {n: (src.blend_coeffs(m, pheno_train).numpy(), src.blend_coeffs(m, pheno_test).numpy()) for n, m in models.items()}
    # Every rig's model must give the same rest vertices (their blendshape bases differ).
    check = {}
    for n in models:
        v = src.evaluate(parts[n], coeffs[n][1][:8], "verts")
        check[n] = float(np.abs(v - src.evaluate(parts["default"], coeffs["default"][1][:8], "verts")).max())
    report["rest_vertex_agreement_between_rigs_m"] = check
    if max(check.values()) > 1e-8:
        raise RuntimeError(f"rigs disagree on rest vertices: {check}")

    c_train, c_test = coeffs["default"]
    pca = ShapePca(c_train, parts["default"]["verts0"], parts["default"]["verts_bs"])
    k = args.k
    if k < 16 or k > pca.rank:
        raise SystemExit(f"--k must be in [16, {pca.rank}]")
    template = pca.mean_verts
    shape_dirs = pca.shape_dirs(k)
    beta_train = pca.train_beta[:, :k]
    beta_test = pca.project(c_test, k)
    beta_test_full = pca.project(c_test, pca.rank)
    errs = {}
    for kk in sorted({10, 16, 24, 32, k}):
        if kk <= pca.rank:
            errs[str(kk)] = mm_stats(pca.vertex_errors(c_test, kk))
    ages = pheno_train[:, ref.phenotype_labels.index("age")].numpy()
    report["pca"] = {
        "rank": pca.rank,
        "k": k,
        "explained_variance": round(float(pca.eigvals[:k].sum() / pca.eigvals.sum()), 8),
        "held_out_vertex_error": errs,
        "train_bodies": args.n_train,
        "test_bodies": args.n_test,
        "train_age_slider_below_0.67": round(float((ages < 0.67).mean()), 4),
    }
    log.info("PCA rank %d, held-out errors %s", pca.rank, errs)

    # --- mesh, UVs, parts, mirror ------------------------------------------------
    faces = ref.faces.numpy().astype(np.int64)
    if faces.shape[1] != 3:
        raise RuntimeError("expected a triangulated topology")
    vol = md.signed_volume(template, faces)
    if vol < 0:
        faces = faces[:, [0, 2, 1]]
    report["mesh"] = {"vertices": len(template), "faces": len(faces), "signed_volume_m3": abs(vol), "flipped": vol < 0}
    uv_all = ref.texture_coordinates.numpy()
    fuv_all = ref.face_texture_coordinate_indices.numpy().astype(np.int64)
    if vol < 0:
        fuv_all = fuv_all[:, [0, 2, 1]]
    uv, face_uv = md.compact_uvs(uv_all, fuv_all)
    face_island = md.uv_islands(face_uv, len(uv))
    face_label, unmatched = md.face_parts(ref)
    vertex_part = md.vertex_parts(faces, face_label, len(template))
    islands = []
    for i in range(int(face_island.max()) + 1):
        sel = face_island == i
        counts = np.bincount(face_label[sel], minlength=len(md.PART_NAMES))
        islands.append({"island": i, "faces": int(sel.sum()), "part": md.PART_NAMES[int(np.argmax(counts))]})
    part_centres = {p: template[vertex_part == i].mean(axis=0).round(4).tolist() for i, p in enumerate(md.PART_NAMES)}
    report["uv"] = {"coords": len(uv), "islands": islands, "uv_min": uv.min(0).tolist(), "uv_max": uv.max(0).tolist()}
    report["parts"] = {"unmatched_faces": unmatched, "vertex_counts": np.bincount(vertex_part, minlength=7).tolist(), "centres": part_centres}
    if part_centres["hand_l"][0] <= 0 or part_centres["foot_l"][0] <= 0 or part_centres["head"][1] <= 0:
        raise RuntimeError(f"frame check failed: part centres {part_centres}")
    mirror_file = Path(anny.__file__).parent / "data/mpfb2/mesh_metadata/hm08.mirror"
    mirror = md.mirror_table(mirror_file, ref.base_mesh_vertex_indices.numpy())
    flipped = template[mirror] * np.array([-1.0, 1.0, 1.0])
    mirror_err = np.linalg.norm(flipped - template, axis=1)
    report["mirror"] = {"involution": bool(np.all(mirror[mirror] == np.arange(len(mirror)))), **mm_stats(mirror_err)}
    if not report["mirror"]["involution"]:
        raise RuntimeError("mirror table is not an involution")

    # --- rigs ----------------------------------------------------------------------
    tensors: dict[str, np.ndarray] = {}
    rig_meta = []
    rig_info = {}
    exported = {}
    for name, m in models.items():
        c_tr, c_te = coeffs[name]
        heads_tr = src.evaluate(parts[name], c_tr, "heads")
        tails_tr = src.evaluate(parts[name], c_tr, "tails")
        heads_te = src.evaluate(parts[name], c_te, "heads")
        names = list(m.bone_labels)
        parents = [int(p) for p in m.bone_parents]
        if name == "body":
            dn = list(models["default"].bone_labels)
            dh_tr = src.evaluate(parts["default"], coeffs["default"][0], "heads")
            dt_tr = src.evaluate(parts["default"], coeffs["default"][0], "tails")
            dh_te = src.evaluate(parts["default"], coeffs["default"][1], "heads")
            extra_h, extra_t, extra_te = [], [], []
            for jn, parent, head_src, tail_src in rg.BODY_END_JOINTS:
                hi = [dn.index(b) for b in head_src]
                ti = [dn.index(b) for b in tail_src]
                extra_h.append(dh_tr[:, hi].mean(axis=1))
                extra_t.append(dt_tr[:, ti].mean(axis=1))
                extra_te.append(dh_te[:, hi].mean(axis=1))
                names.append(jn)
                parents.append(names.index(parent))
            heads_tr = np.concatenate([heads_tr, np.stack(extra_h, 1)], axis=1)
            tails_tr = np.concatenate([tails_tr, np.stack(extra_t, 1)], axis=1)
            heads_te = np.concatenate([heads_te, np.stack(extra_te, 1)], axis=1)
        rg.check_tree(parents)
        j_tmpl, j_dirs = regress_points(beta_train, heads_tr)
        t_tmpl, t_dirs = regress_points(beta_train, tails_tr)
        j_pred = j_tmpl[None] + np.einsum("bk,kjd->bjd", beta_test, j_dirs)
        # Linearity check: with every PCA direction the joint prediction must be exact.
        full_beta_tr = pca.train_beta[:, : pca.rank]
        jf_tmpl, jf_dirs = regress_points(full_beta_tr, heads_tr)
        jf_pred = jf_tmpl[None] + np.einsum("bk,kjd->bjd", beta_test_full, jf_dirs)
        sj, sw, dev = rg.sparse_skin(m.vertex_bone_indices.numpy(), m.vertex_bone_weights.numpy())
        key = f"rig.{name}."
        tensors[key + "joint_template"] = j_tmpl.astype(np.float32)
        tensors[key + "joint_shape_dirs"] = j_dirs.astype(np.float32)
        tensors[key + "tail_template"] = t_tmpl.astype(np.float32)
        tensors[key + "tail_shape_dirs"] = t_dirs.astype(np.float32)
        tensors[key + "skin_joints"] = sj
        tensors[key + "skin_weights"] = sw
        rig_meta.append({"name": name, "joints": names, "parents": parents})
        exported[name] = {"names": names, "parents": parents, "model": m}
        rig_info[name] = {
            "anny_spec": src.RIG_SPECS[name],
            "joints": len(names),
            "max_influences": int(sw.shape[1]),
            "weight_sum_deviation_before_renorm": dev,
            "joint_error_held_out": mm_stats(np.linalg.norm(j_pred - heads_te, axis=-1)),
            "joint_linearity_error_full_rank": mm_stats(np.linalg.norm(jf_pred - heads_te, axis=-1)),
        }
        log.info("rig %s: %s", name, rig_info[name])
    report["rigs"] = rig_info

    body = exported["body"]
    body_tmpl = tensors["rig.body.joint_template"].astype(np.float64)
    terms, readable = rg.smpl24_terms(body["names"], body_tmpl)
    smpl24_names = [
        "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
        "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
        "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
        "left_hand", "right_hand",
    ]
    smpl24 = [terms[n] for n in smpl24_names]
    report["smpl24"] = {n: readable[n] for n in smpl24_names}
    report["smpl24_template_positions"] = {
        n: np.round(sum(w * body_tmpl[j] for j, w in terms[n]), 4).tolist() for n in smpl24_names
    }

    # --- asset -----------------------------------------------------------------------
    tensors.update(
        {
            "template": template.astype(np.float32),
            "faces": faces.astype(np.uint32),
            "shape_dirs": shape_dirs.astype(np.float32),
            "uv_coords": uv.astype(np.float32),
            "face_uvs": face_uv.astype(np.uint32),
            "face_island": face_island.astype(np.uint16),
            "vertex_part": vertex_part.astype(np.uint8),
            "mirror": mirror.astype(np.uint32),
        }
    )
    pop = (
        f"{args.n_train} anny phenotypes (seed {args.seed}): {1 - args.child_fraction - args.uniform_fraction:.0%} adults 18-80 y "
        f"from anny's WHO-calibrated SimpleShapeDistribution, {args.uniform_fraction:.0%} adults with uniform sliders "
        f"(age slider 0.67-0.90), {args.child_fraction:.0%} children/teens 6-17 y (calibrated); "
        f"held out: {args.n_test} bodies (seed {args.seed + 1})"
    )
    e = errs[str(k)]
    meta = {
        "format": "densebody-body/1",
        "name": "anny-0.6.2-body",
        "licence": "MakeHuman/MPFB2 assets CC0 1.0; Anny code Apache-2.0 (NAVER). See assets/body/ATTRIBUTION.md",
        "frame": "gltf: metres, +Y up, faces +Z, subject's left +X",
        "uv_layout": "anny-body-v1",
        "num_shapes": k,
        "part_names": md.PART_NAMES,
        "rigs": rig_meta,
        "fit_rig": "body",
        "smpl24": {"rig": "body", "terms": smpl24},
        "pca": {
            "population": pop,
            "k": k,
            "test_mean_mm": e["mean_mm"],
            "test_max_mm": e["max_mm"],
            "held_out_vertex_error": errs,
            "source": f"anny {anny.__version__}, topology {src.TOPOLOGY}",
        },
    }
    from safetensors.numpy import save_file

    ordered = {n: np.ascontiguousarray(tensors[n]) for n in sorted(tensors)}
    write_atomic(args.out, lambda p: save_file(ordered, str(p), metadata={"densebody": json.dumps(meta)}))
    size = args.out.stat().st_size
    report["asset_bytes"] = size
    log.info("wrote %s (%d bytes)", args.out, size)
    if size > MAX_ASSET_BYTES:
        raise RuntimeError(f"asset is {size} bytes, over {MAX_ASSET_BYTES}")

    # --- golden fixtures ------------------------------------------------------------
    report["fixtures"] = make_fixtures(args, tensors, exported, pheno_test, coeffs, parts, k)
    report["seconds"] = round(time.time() - t0, 1)
    write_atomic(args.report, lambda p: p.write_text(json.dumps(report, indent=1) + "\n"))
    log.info("done in %.0f s", report["seconds"])
    return 0


def make_fixtures(args, tensors, exported, pheno_test, coeffs, parts, k) -> dict:
    from safetensors.numpy import save_file

    rng = np.random.default_rng(args.seed + 2)
    f64 = {n: t.astype(np.float64) for n, t in tensors.items() if t.dtype == np.float32}
    out, cases, info = {}, [], {}
    sigma = {"mixamo": 0.35, "body": 0.35, "default": 0.25, "game_engine": 0.3, "cmu_mb": 0.3}
    n_cases = {"mixamo": 3, "body": 2, "default": 1, "game_engine": 1, "cmu_mb": 1}
    n_v = len(f64["template"])
    vertex_ids = np.arange(0, n_v, 7, dtype=np.uint32)
    for rig in FIXTURE_RIGS:
        e = exported[rig]
        key = f"rig.{rig}."
        weights = fx.dense_weights_of(e["model"], len(e["names"]))
        for c in range(n_cases[rig]):
            beta = np.zeros(k) if c == 0 and n_cases[rig] > 1 else rng.normal(0.0, 1.0, size=k)
            theta, trans = fx.random_pose(rng, len(e["names"]), sigma[rig])
            rest_v = f64["template"] + np.einsum("k,kvd->vd", beta, f64["shape_dirs"])
            rest_j = f64[key + "joint_template"] + np.einsum("k,kjd->jd", beta, f64[key + "joint_shape_dirs"])
            verts, joints = fx.package_pose(e["parents"], rest_j, rest_v, weights, theta, trans)
            name = f"{rig}_{c}"
            cases.append({"name": name, "rig": rig})
            out[f"{name}.beta"] = beta.astype(np.float32)
            out[f"{name}.theta"] = theta.astype(np.float32)
            out[f"{name}.translation"] = trans.astype(np.float32)
            out[f"{name}.vertex_ids"] = vertex_ids
            out[f"{name}.vertices"] = verts[vertex_ids].astype(np.float32)
            out[f"{name}.joints"] = joints.astype(np.float32)
        # anny's full forward (exact rest shape, anny frame) vs the chain above.
        m = e["model"]
        nb = len(m.bone_labels)
        ph = pheno_test[0].numpy()
        rv = src.evaluate(parts[rig], coeffs[rig][1][:1], "verts")[0]
        rj = src.evaluate(parts[rig], coeffs[rig][1][:1], "heads")[0]
        theta, trans = fx.random_pose(rng, nb, sigma[rig])
        par = e["parents"][:nb]
        info[f"{rig}_model_forward_vs_chain_max_m"] = fx.check_against_model_forward(m, ph, rv, rj, par, theta, trans)
    meta = {"cases": cases, "tolerance_m": 1e-4, "source": "anny 0.6.2 kinematics.forward_kinematic('local-ref') + dense LBS"}
    write_atomic(args.fixtures, lambda p: save_file(out, str(p), metadata={"golden": json.dumps(meta)}))
    info["bytes"] = args.fixtures.stat().st_size
    info["cases"] = [c["name"] for c in cases]
    log.info("fixtures: %s", info)
    return info


if __name__ == "__main__":
    sys.exit(main())
