#!/usr/bin/env python3
"""Golden values for the Rust BlazePose port, from MediaPipe itself plus our own reproduction.

Usage: reference.py IMAGE OUT.json [--models assets/pose] [--image-source TEXT]

1. Runs the legacy MediaPipe Pose still-image graph (mediapipe==0.10.21,
   model_complexity=2 = heavy, segmentation on, no smoothing) and records the
   33 landmarks (pixels), world landmarks (metres), the segmentation mask
   summary, and the detection/ROI the graph used.
2. Re-implements the same pipeline in plain numpy on the converted ONNX models
   (onnxruntime) and records every intermediate the Rust code needs: detector
   letterbox, anchor decode, weighted NMS, ROI, the 256x256 crop affine,
   landmark decode, heatmap refinement and projection back to the image.
   The max differences against MediaPipe are written to the JSON.

The constants below were read from the graph configs compiled into the
mediapipe 0.10.21 wheel (PoseDetectionCpu, PoseDetectionToRoi,
PoseLandmarkByRoiCpu, TensorsToPoseLandmarksAndSegmentation,
PoseLandmarksAndSegmentationInverseProjection).  The crop uses
cv2.warpPerspective exactly as MediaPipe's OpenCV ImageToTensor converter does
(fixed point: source coordinates rounded to 1/32 px, 15-bit bilinear weights).
"""
import argparse
import hashlib
import json
import math
import os
import sys

import cv2
import numpy as np
import onnxruntime as ort

# --- PoseDetectionCpu ---------------------------------------------------------
DET_SIZE = 224                 # letterboxed input, RGB in [-1, 1], zero border
ANCHOR_STRIDES = [8, 16, 32, 32, 32]
ANCHOR_MIN_SCALE, ANCHOR_MAX_SCALE = 0.1484375, 0.75
SCORE_CLIP = 100.0             # raw logits clipped to +-100 before the sigmoid
MIN_SCORE = 0.5                # min_detection_confidence
NMS_IOU = 0.3                  # weighted NMS, IoU strictly above this merges
# --- PoseDetectionToRoi ---------------------------------------------------------
ROI_SCALE = 1.25               # square_long, then x1.25
ROI_TARGET_ANGLE = math.pi / 2  # keypoint 0 (mid-hip) -> keypoint 1 points "up"
# --- PoseLandmarkByRoiCpu / TensorsToPoseLandmarksAndSegmentation ----------------
LM_SIZE = 256                  # rotated crop, RGB in [0, 1], replicate border
NUM_LM = 39                    # 33 pose + 2 auxiliary (ROI tracking) + 4 unused
POSE_FLAG_MIN = 0.5            # ThresholdingCalculator on Identity_1 (min_tracking_confidence)
REFINE_KERNEL = 9                # window size; see note in refine_from_heatmap()
REFINE_MIN_CONF = 0.5          # min_confidence_to_refine (proto default)

NAMES = ["nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
         "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
         "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
         "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
         "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
         "right_heel", "left_foot_index", "right_foot_index"]


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


def f(x):
    """float32 value -> JSON-friendly float (shortest repr that round-trips the float32)."""
    return float(np.format_float_positional(np.float32(x), unique=True, trim="-"))


def sha256(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def mask_positions(w, h):
    """20 fixed sample positions: a 5x4 grid of cell centres (integer pixels)."""
    return [(int((i + 0.5) * w / 5), int((j + 0.5) * h / 4)) for j in range(4) for i in range(5)]


# ---------------------------------------------------------------------------
# 1. MediaPipe itself
# ---------------------------------------------------------------------------
def run_mediapipe(rgb):
    import mediapipe as mp
    from mediapipe.python.solution_base import SolutionBase
    from mediapipe.python.solutions import pose as mp_pose

    # Same graph and settings as mp.solutions.pose.Pose(static_image_mode=True,
    # model_complexity=2, enable_segmentation=True, smooth_landmarks=False,
    # min_detection_confidence=0.5), built directly so that we also get the
    # detection and ROI streams, and the presence values Pose.process() clears.
    sol = SolutionBase(
        binary_graph_path=mp_pose._BINARYPB_FILE_PATH,
        side_inputs={"model_complexity": 2, "smooth_landmarks": False, "enable_segmentation": True,
                     "smooth_segmentation": False, "use_prev_landmarks": False},
        calculator_params={
            "posedetectioncpu__TensorsToDetectionsCalculator.min_score_thresh": MIN_SCORE,
            "poselandmarkbyroicpu__tensorstoposelandmarksandsegmentation__ThresholdingCalculator.threshold":
                POSE_FLAG_MIN},
        outputs=["pose_landmarks", "pose_world_landmarks", "segmentation_mask", "pose_detection",
                 "pose_rect_from_detection"])
    r = sol.process({"image": rgb})
    sol.close()
    h, w = rgb.shape[:2]
    out = {"mediapipe_version": mp.__version__, "pose_found": r.pose_landmarks is not None}
    if r.pose_detection is not None:
        loc = r.pose_detection.location_data
        bb = loc.relative_bounding_box
        out["detection"] = {
            "score": f(r.pose_detection.score[0]),
            "box_px": [f(bb.xmin * w), f(bb.ymin * h), f(bb.width * w), f(bb.height * h)],
            "keypoints_px": [[f(k.x * w), f(k.y * h)] for k in loc.relative_keypoints]}
    else:
        out["detection"] = None
    if r.pose_rect_from_detection is not None:
        rr = r.pose_rect_from_detection
        out["roi"] = {"x_center_px": f(rr.x_center * w), "y_center_px": f(rr.y_center * h),
                      "width_px": f(rr.width * w), "height_px": f(rr.height * h), "rotation_rad": f(rr.rotation)}
    else:
        out["roi"] = None
    if r.pose_landmarks is not None:
        out["pose_landmarks"] = [
            {"index": i, "name": NAMES[i], "x_px": f(p.x * w), "y_px": f(p.y * h), "z": f(p.z),
             "visibility": f(p.visibility), "presence": f(p.presence)}
            for i, p in enumerate(r.pose_landmarks.landmark)]
        out["pose_world_landmarks"] = [
            {"index": i, "name": NAMES[i], "x_m": f(p.x), "y_m": f(p.y), "z_m": f(p.z),
             "visibility": f(p.visibility), "presence": f(p.presence)}
            for i, p in enumerate(r.pose_world_landmarks.landmark)]
    if r.segmentation_mask is not None:
        out["segmentation_mask"] = mask_summary(np.asarray(r.segmentation_mask, np.float32))
    return out, (np.asarray(r.segmentation_mask, np.float32) if r.segmentation_mask is not None else None)


def mask_summary(m):
    h, w = m.shape
    return {"shape": [h, w], "sum": float(m.astype(np.float64).sum()),
            "count_gt_0_5": int((m > 0.5).sum()),
            "samples": [{"x": x, "y": y, "value": f(m[y, x])} for x, y in mask_positions(w, h)]}


# ---------------------------------------------------------------------------
# 2. Our reproduction (what the Rust code does)
# ---------------------------------------------------------------------------
def ssd_anchors():
    """SsdAnchorsCalculator for the config above: fixed_anchor_size, so only the
    centres matter.  Layers sharing a stride are merged; each layer adds
    2 anchors (aspect 1 + the interpolated scale) per cell: 28*28*2 + 14*14*2 +
    7*7*6 = 2254."""
    centres = []
    layer = 0
    while layer < len(ANCHOR_STRIDES):
        last = layer
        per_cell = 0
        while last < len(ANCHOR_STRIDES) and ANCHOR_STRIDES[last] == ANCHOR_STRIDES[layer]:
            per_cell += 2
            last += 1
        n = math.ceil(DET_SIZE / ANCHOR_STRIDES[layer])
        for y in range(n):
            for x in range(n):
                centres += [((x + 0.5) / n, (y + 0.5) / n)] * per_cell
        layer = last
    return np.array(centres, np.float32)


def roi_crop_matrix(cx, cy, w, h, rotation, out_w, out_h):
    """Image->crop 3x3 matrix exactly as MediaPipe's OpenCV converter builds it:
    cv::RotatedRect corners (bottom-left, top-left, top-right, bottom-right)
    mapped to (0,H), (0,0), (W,0), (W,H) with getPerspectiveTransform."""
    src = cv2.boxPoints(((float(cx), float(cy)), (float(w), float(h)), float(np.float32(rotation) * np.float32(180.0 / math.pi))))
    dst = np.array([[0, out_h], [0, 0], [out_w, 0], [out_w, out_h]], np.float32)
    return cv2.getPerspectiveTransform(src.astype(np.float32), dst)


def letterbox_roi(w, h, out_w, out_h):
    """keep_aspect_ratio: grow the whole-image ROI to the tensor aspect; returns
    the ROI size and the (left, top, right, bottom) padding as fractions."""
    tensor_aspect = out_h / out_w
    roi_aspect = h / w
    if tensor_aspect > roi_aspect:
        pad = (1.0 - roi_aspect / tensor_aspect) / 2.0
        return float(w), float(w) * tensor_aspect, (0.0, pad, 0.0, pad)
    pad = (1.0 - tensor_aspect / roi_aspect) / 2.0
    return float(h) / tensor_aspect, float(h), (pad, 0.0, pad, 0.0)


def iou(a, b):
    """IoU of [xmin, ymin, xmax, ymax] boxes (relative coords)."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def weighted_nms(boxes, kps, scores):
    """NonMaxSuppressionCalculator WEIGHTED: take the best remaining box, average
    (score-weighted) it with every box whose IoU with it is > 0.3 (itself included),
    keep the best box's score."""
    order = sorted(range(len(scores)), key=lambda i: -scores[i])
    out = []
    while order:
        top = order[0]
        cand = [i for i in order if iou(boxes[i], boxes[top]) > NMS_IOU]
        rest = [i for i in order if i not in cand]
        s = np.array([scores[i] for i in cand], np.float64)
        box = (boxes[cand] * s[:, None]).sum(0) / s.sum()
        kp = (kps[cand] * s[:, None, None]).sum(0) / s.sum()
        out.append({"score": float(scores[top]), "box": box, "keypoints": kp, "merged": len(cand)})
        if len(rest) == len(order):
            break
        order = rest
    return out


def run_detector(rgb, model):
    h, w = rgb.shape[:2]
    roi_w, roi_h, pad = letterbox_roi(w, h, DET_SIZE, DET_SIZE)
    m = roi_crop_matrix(w / 2.0, h / 2.0, roi_w, roi_h, 0.0, DET_SIZE, DET_SIZE)
    crop = cv2.warpPerspective(rgb, m, (DET_SIZE, DET_SIZE), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    x = crop.astype(np.float32) * np.float32(2.0 / 255.0) - np.float32(1.0)
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    reg, cls = sess.run(["Identity", "Identity_1"], {"input_1": x[None]})
    reg, cls = reg[0], cls[0, :, 0]
    scores = sigmoid(np.clip(cls, -SCORE_CLIP, SCORE_CLIP))
    anchors = ssd_anchors()
    # reverse_output_order: [x, y, w, h, kp0x, kp0y, ...] in 224-px units around the anchor
    cxy = reg[:, 0:2] / DET_SIZE + anchors
    wh = reg[:, 2:4] / DET_SIZE
    boxes = np.concatenate([cxy - wh / 2, cxy + wh / 2], 1)
    kps = reg[:, 4:12].reshape(-1, 4, 2) / DET_SIZE + anchors[:, None, :]
    keep = np.nonzero(scores >= MIN_SCORE)[0]
    dets = weighted_nms(boxes[keep], kps[keep], scores[keep])
    # DetectionLetterboxRemovalCalculator: back to whole-image relative coordinates
    left, top, right, bottom = pad
    sx, sy = 1.0 - left - right, 1.0 - top - bottom
    for d in dets:
        d["box"] = (d["box"] - [left, top, left, top]) / [sx, sy, sx, sy]
        d["keypoints"] = (d["keypoints"] - [left, top]) / [sx, sy]
    info = {"letterbox_padding_ltrb": [f(p) for p in pad], "num_anchors": int(len(anchors)),
            "num_above_threshold": int(len(keep)), "max_score": f(scores.max())}
    return dets, info


def detection_to_roi(det, w, h):
    """AlignmentPointsRectsCalculator + RectTransformationCalculator."""
    (x0, y0), (x1, y1) = det["keypoints"][0] * [w, h], det["keypoints"][1] * [w, h]
    size = 2.0 * math.hypot(x1 - x0, y1 - y0) * ROI_SCALE  # square: width == height in pixels
    rot = ROI_TARGET_ANGLE - math.atan2(-(y1 - y0), x1 - x0)
    rot = rot - 2 * math.pi * math.floor((rot + math.pi) / (2 * math.pi))  # NormalizeRadians
    return {"x_center_px": x0, "y_center_px": y0, "size_px": size, "rotation_rad": rot}


def refine_from_heatmap(lm, hm):
    """RefineLandmarksFromHeatmapCalculator: sigmoid(heatmap) weighted mean of the
    cell indices in a kernel x kernel window around int(x*64), int(y*64); used only
    when the window's max confidence >= 0.5.  x = mean_col / 64 (no +0.5).

    Kernel: the graph compiled into the 0.10.21 wheel carries kernel_size: 7, but
    MediaPipe's output on astronaut.png matches a 9x9 window (the proto default):
    max 0.09 px with 9 against 4.2 px with 7, so 9 is what actually runs."""
    hh, hw, _ = hm.shape
    off = (REFINE_KERNEL - 1) // 2
    out = lm.copy()
    for i in range(lm.shape[0]):
        col, row = int(lm[i, 0] * hw), int(lm[i, 1] * hh)  # C++ float->int truncation
        if col < 0 or col >= hw or row < 0 or row >= hh:
            continue
        r0, r1 = max(0, row - off), min(hh, row + off + 1)
        c0, c1 = max(0, col - off), min(hw, col + off + 1)
        conf = sigmoid(hm[r0:r1, c0:c1, i])
        s = conf.sum()
        if conf.max() >= REFINE_MIN_CONF and s > 0:
            rows, cols = np.mgrid[r0:r1, c0:c1]
            out[i, 0] = (cols * conf).sum() / hw / s
            out[i, 1] = (rows * conf).sum() / hh / s
    return out


def run_landmarks(rgb, roi, model):
    h, w = rgb.shape[:2]
    m = roi_crop_matrix(roi["x_center_px"], roi["y_center_px"], roi["size_px"], roi["size_px"],
                        roi["rotation_rad"], LM_SIZE, LM_SIZE)
    crop = cv2.warpPerspective(rgb, m, (LM_SIZE, LM_SIZE), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
    x = crop.astype(np.float32) * np.float32(1.0 / 255.0)
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    names = ["Identity", "Identity_1", "Identity_2", "Identity_3", "Identity_4"]
    lm_raw, flag, seg, hm, world = sess.run(names, {"input_1": x[None]})
    lm_raw = lm_raw.reshape(NUM_LM, 5)
    # TensorsToLandmarksCalculator: crop pixels -> [0,1]; z scaled like x
    lm = np.stack([lm_raw[:, 0] / LM_SIZE, lm_raw[:, 1] / LM_SIZE, lm_raw[:, 2] / LM_SIZE], 1)
    vis, pres = sigmoid(lm_raw[:, 3]), sigmoid(lm_raw[:, 4])
    lm = refine_from_heatmap(lm, hm[0])
    # LandmarkProjectionCalculator (NORM_RECT): rotate about the crop centre, scale by the ROI
    c, s = math.cos(roi["rotation_rad"]), math.sin(roi["rotation_rad"])
    dx, dy = lm[:, 0] - 0.5, lm[:, 1] - 0.5
    px = (c * dx - s * dy) * roi["size_px"] + roi["x_center_px"]
    py = (s * dx + c * dy) * roi["size_px"] + roi["y_center_px"]
    pz = lm[:, 2] * roi["size_px"] / w
    # WorldLandmarkProjectionCalculator: rotate x/y by the ROI rotation, metres
    wl = world.reshape(NUM_LM, 3)
    wx, wy = c * wl[:, 0] - s * wl[:, 1], s * wl[:, 0] + c * wl[:, 1]
    # Segmentation: sigmoid, then warpAffine back to the image (inverse map, zero border)
    mask = cv2.warpAffine(sigmoid(seg[0, :, :, 0]).astype(np.float32), m[:2].astype(np.float32), (w, h),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=0)
    a = np.linalg.inv(m)
    return {
        "crop_affine_crop_to_image": [[float(v) for v in a[0]], [float(v) for v in a[1]]],
        "crop_matrix_row3": [float(v) for v in a[2]],
        "crop_sha256": hashlib.sha256(np.ascontiguousarray(crop).tobytes()).hexdigest(),
        "pose_flag": f(flag[0, 0]),
        "lm": np.stack([px, py, pz, vis, pres], 1)[:33],
        "world": np.stack([wx, wy, wl[:, 2]], 1)[:33],
        "mask": mask,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("image")
    ap.add_argument("out")
    ap.add_argument("--models", default=os.path.join(os.path.dirname(__file__), "..", "..", "assets", "pose"))
    ap.add_argument("--image-source", default="", help="provenance of the image, stored in the JSON")
    a = ap.parse_args()
    bgr = cv2.imread(a.image, cv2.IMREAD_COLOR)
    rgb = np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    h, w = rgb.shape[:2]
    det_model = os.path.join(a.models, "pose_detection.onnx")
    lm_model = os.path.join(a.models, "pose_landmark_heavy.onnx")

    mp_out, mp_mask = run_mediapipe(rgb)
    doc = {"generator": "tools/pose_model/reference.py",
           "image": {"file": os.path.basename(a.image), "source": a.image_source, "sha256": sha256(a.image),
                     "width": w, "height": h},
           "settings": {"model_complexity": 2, "static_image_mode": True, "enable_segmentation": True,
                        "smooth_landmarks": False, "min_detection_confidence": MIN_SCORE,
                        "note": "landmark x_px = x*width, y_px = y*height; z as MediaPipe gives it "
                                "(normalised, same scale as x); presence is from the graph "
                                "(mp.solutions.pose.Pose.process clears it)"},
           "mediapipe": mp_out}

    dets, det_info = run_detector(rgb, det_model)
    rep = {"models": {"detector": {"file": "assets/pose/pose_detection.onnx", "sha256": sha256(det_model)},
                      "landmark": {"file": "assets/pose/pose_landmark_heavy.onnx", "sha256": sha256(lm_model)}},
           "detector": dict(det_info, detections=[
               {"score": f(d["score"]), "merged_boxes": d["merged"],
                "box_px_xyxy": [f(d["box"][0] * w), f(d["box"][1] * h), f(d["box"][2] * w), f(d["box"][3] * h)],
                "keypoints_px": [[f(k[0] * w), f(k[1] * h)] for k in d["keypoints"]]} for d in dets])}
    if dets:
        roi = detection_to_roi(dets[0], w, h)
        rep["roi"] = {k: f(v) for k, v in roi.items()}
        r = run_landmarks(rgb, roi, lm_model)
        rep["crop"] = {"size": LM_SIZE, "affine_crop_to_image": r["crop_affine_crop_to_image"],
                       "perspective_row3": r["crop_matrix_row3"],
                       "note": "image = A @ [u, v, 1] for crop pixel (u, v) (inverse of the "
                               "getPerspectiveTransform matrix; its third row is ~[0, 0, 1]); OpenCV "
                               "warpPerspective INTER_LINEAR on uint8 RGB, BORDER_REPLICATE, then /255",
                       "crop_rgb_u8_sha256": r["crop_sha256"]}
        rep["pose_flag"] = r["pose_flag"]
        rep["refinement"] = {"kernel_size": REFINE_KERNEL, "min_confidence": REFINE_MIN_CONF}
        lm, wl = r["lm"], r["world"]
        rep["pose_landmarks"] = [{"index": i, "x_px": f(p[0]), "y_px": f(p[1]), "z": f(p[2]),
                                  "visibility": f(p[3]), "presence": f(p[4])} for i, p in enumerate(lm)]
        rep["pose_world_landmarks"] = [{"index": i, "x_m": f(v[0]), "y_m": f(v[1]), "z_m": f(v[2])}
                                       for i, v in enumerate(wl)]
        rep["segmentation_mask"] = mask_summary(r["mask"])
        if mp_out.get("pose_landmarks"):
            ml = np.array([[p["x_px"], p["y_px"], p["z"], p["visibility"], p["presence"]]
                           for p in mp_out["pose_landmarks"]])
            mw = np.array([[p["x_m"], p["y_m"], p["z_m"]] for p in mp_out["pose_world_landmarks"]])
            diff = {"landmarks_px": float(np.abs(lm[:, :2] - ml[:, :2]).max()),
                    "landmarks_z": float(np.abs(lm[:, 2] - ml[:, 2]).max()),
                    "visibility": float(np.abs(lm[:, 3] - ml[:, 3]).max()),
                    "presence": float(np.abs(lm[:, 4] - ml[:, 4]).max()),
                    "world_m": float(np.abs(wl - mw).max())}
            if mp_out.get("roi"):
                mr = mp_out["roi"]
                diff["roi_center_px"] = float(max(abs(roi["x_center_px"] - mr["x_center_px"]),
                                                  abs(roi["y_center_px"] - mr["y_center_px"])))
                diff["roi_size_px"] = float(abs(roi["size_px"] - mr["width_px"]))
                diff["roi_rotation_rad"] = float(abs(roi["rotation_rad"] - mr["rotation_rad"]))
            if mp_mask is not None:
                diff["mask"] = float(np.abs(r["mask"] - mp_mask).max())
                diff["mask_mean"] = float(np.abs(r["mask"] - mp_mask).mean())
            rep["max_abs_diff_vs_mediapipe"] = diff
    doc["reproduction"] = rep
    with open(a.out, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    print("%s: mediapipe pose_found=%s, detections=%d, max score %s" % (
        a.image, mp_out["pose_found"], len(dets), det_info["max_score"]))
    if "max_abs_diff_vs_mediapipe" in rep:
        print("  max |ours - mediapipe|: " + ", ".join("%s %.3g" % kv for kv in rep["max_abs_diff_vs_mediapipe"].items()))


if __name__ == "__main__":
    sys.exit(main())
