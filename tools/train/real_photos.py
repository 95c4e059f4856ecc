#!/usr/bin/env python3
"""How well weights agree with the evidence on real photos (no ground truth).

For every person the pose model finds in each photo, runs `densebody reconstruct
--person N --json` with each weights file and prints, per weights:

- fit_residual_mm: mean distance of the network's dense surface from the fitted
  body (the keypoint-guided fit follows the landmarks; a network whose surface
  sits close to it agrees with the evidence);
- landmark_error_px: median distance of the fitted landmarks from the detected ones;
- landmark_pck 0.05 / 0.1: share of seen landmarks within 0.05 / 0.1 of the
  person's box height.

usage: tools/train/real_photos.py [--densebody BIN] --weights W1 [W2 ...]
       [--sheet OUT.png --sheet-photos P1 [P2 ...] [--labels L1 L2 ...]] -- PHOTO...
Photos with nobody in them are listed and skipped. docs/MODEL_CARD.md uses it on
the astronaut, the example render and package photos (not committed).

--sheet draws docs/images/real_photos.png: one row per --sheet-photos photo (the
largest person), one column per weights file (labelled --labels, default the
file names), each `reconstruct --preview` (photo view and side view). Needs Pillow.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def reconstruct(binary, photo, weights, person, out):
    cmd = [binary, "reconstruct", photo, "-o", out, "--json", "--weights", weights]
    if person is not None:
        cmd += ["--person", str(person)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode == 3:
        return None
    if p.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr[-1500:]}")
    return json.loads(p.stdout)


def sheet(binary, weights, labels, photos, out, tmp, column_width=600):
    """Previews of `photos` (rows) with each of `weights` (columns), side by side."""
    from PIL import Image, ImageDraw

    rows = []
    for photo in photos:
        row = []
        for k, w in enumerate(weights):
            prev = os.path.join(tmp, f"preview{k}.png")
            cmd = [binary, "reconstruct", photo, "-o", os.path.join(tmp, "a.glb"),
                   "--weights", w, "--preview", prev]
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                sys.exit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr[-1500:]}")
            im = Image.open(prev).convert("RGB")
            row.append(im.resize((column_width, round(im.height * column_width / im.width))))
        rows.append(row)
    head = 24
    # The previews' own background, so that a shorter preview leaves no white gap.
    background = rows[0][0].getpixel((rows[0][0].width - 1, rows[0][0].height - 1))
    canvas = Image.new("RGB", (column_width * len(weights), head + sum(max(i.height for i in r) for r in rows)),
                       background)
    draw = ImageDraw.Draw(canvas)
    draw.rectangle((0, 0, canvas.width, head), fill=(255, 255, 255))
    for k, label in enumerate(labels):
        draw.text((k * column_width + 6, 6), label, fill=(0, 0, 0))
    y = head
    for r in rows:
        for k, im in enumerate(r):
            canvas.paste(im, (k * column_width, y))
        y += max(i.height for i in r)
    # A 256-colour palette keeps the committed sheet small (a quarter of full colour).
    canvas.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        out, optimize=True)
    print(f"wrote {out} ({canvas.width} x {canvas.height})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--densebody", default=os.path.join(ROOT, "target", "release", "densebody"))
    ap.add_argument("--weights", nargs="+", required=True)
    ap.add_argument("--sheet", help="also draw a preview sheet to this PNG")
    ap.add_argument("--sheet-photos", nargs="+", default=[])
    ap.add_argument("--labels", nargs="+", help="column labels of the sheet (one per weights file)")
    ap.add_argument("photos", nargs="+")
    a = ap.parse_args()
    labels = a.labels or [os.path.basename(w) for w in a.weights]
    if len(labels) != len(a.weights):
        sys.exit(f"{len(labels)} labels for {len(a.weights)} weights files")
    if a.sheet:
        if not a.sheet_photos:
            sys.exit("--sheet needs --sheet-photos")
        with tempfile.TemporaryDirectory() as tmp:
            sheet(a.densebody, a.weights, labels, a.sheet_photos, a.sheet, tmp)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "avatar.glb")
        people = []
        for photo in a.photos:
            first = reconstruct(a.densebody, photo, a.weights[0], None, out)
            if first is None or "person" not in first:
                print(f"{photo}: nobody found, skipped")
                continue
            people += [(photo, i) for i in range(first["person"]["count"])]
        if not people:
            sys.exit("no person in any photo")
        for w in a.weights:
            rows = [reconstruct(a.densebody, photo, w, i, out) for photo, i in people]
            res = [r["fit_residual_mm"] for r in rows]
            err = [r["landmark_error_px"] for r in rows]
            pck = [r["landmark_pck"] or {"0.05": 0.0, "0.1": 0.0} for r in rows]
            print(f"{w}: {len(rows)} people")
            for (photo, i), r, e, p in zip(people, res, err, pck):
                print(f"  {os.path.basename(photo)} person {i}: residual {r:6.1f} mm, "
                      f"landmarks {e:5.1f} px, PCK {p['0.05']:.2f} / {p['0.1']:.2f}")
            print(f"  mean: residual {sum(res) / len(res):.1f} mm, landmarks {sum(err) / len(err):.1f} px, "
                  f"min PCK@0.05 {min(p['0.05'] for p in pck):.2f}, min PCK@0.1 {min(p['0.1'] for p in pck):.2f}")


if __name__ == "__main__":
    main()
