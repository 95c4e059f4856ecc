"""usd-core check of a densebody .usda/.usdc/.usdz.

usage: python usd_check.py AVATAR.usda [EXPECT.json]

Runs every registered UsdValidation validator on the stage (any error fails), checks
the stage metadata, then runs UsdSkel skinning (UsdSkel.Cache, ComputeSkelBindings,
ComputeSkinnedPoints) on every skinned mesh; with EXPECT.json ({"points": [[x,y,z],
...], "tolerance_m": 1e-4}) the skinned points must equal the expected ones.
Prints "DENSEBODY_REPORT {json}"; exits 1 on any failure.
"""
import json
import math
import sys

from pxr import Usd, UsdGeom, UsdSkel, UsdValidation


def main():
    path = sys.argv[1]
    expect = json.load(open(sys.argv[2])) if len(sys.argv) > 2 else None
    fails = []
    stage = Usd.Stage.Open(path)
    if stage is None:
        print("DENSEBODY_REPORT " + json.dumps({"ok": False, "fails": [f"{path}: cannot open"]}))
        sys.exit(1)
    reg = UsdValidation.ValidationRegistry()
    validators = reg.GetOrLoadAllValidators()
    ctx = UsdValidation.ValidationContext(validators)
    errors = ctx.Validate(stage)
    for e in errors:
        fails.append(f"{e.GetName()}: {e.GetMessage()}")
    if not stage.GetDefaultPrim():
        fails.append("no defaultPrim")
    if UsdGeom.GetStageUpAxis(stage) != UsdGeom.Tokens.y:
        fails.append("upAxis is not Y")
    if UsdGeom.GetStageMetersPerUnit(stage) != 1.0:
        fails.append("metersPerUnit is not 1")
    cache = UsdSkel.Cache()
    skinned = 0
    worst = 0.0
    for prim in stage.Traverse():
        if not prim.IsA(UsdSkel.Root):
            continue
        root = UsdSkel.Root(prim)
        cache.Populate(root, Usd.PrimDefaultPredicate)
        for binding in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate):
            skel_query = cache.GetSkelQuery(binding.GetSkeleton())
            if not skel_query:
                fails.append("invalid skeleton query")
                continue
            xforms = skel_query.ComputeSkinningTransforms(Usd.TimeCode.Default())
            if xforms is None:
                fails.append("cannot compute skinning transforms")
                continue
            for target in binding.GetSkinningTargets():
                if not target.HasJointInfluences():
                    fails.append(f"{target.GetPrim().GetPath()}: no joint influences")
                    continue
                pts = UsdGeom.Mesh(target.GetPrim()).GetPointsAttr().Get()
                if not target.ComputeSkinnedPoints(xforms, pts, Usd.TimeCode.Default()):
                    fails.append(f"{target.GetPrim().GetPath()}: ComputeSkinnedPoints failed")
                    continue
                skinned += 1
                if expect is not None:
                    want = expect["points"]
                    if len(want) != len(pts):
                        fails.append(f"{len(pts)} skinned points, expected {len(want)}")
                        continue
                    worst = max(worst, max(math.dist(a, b) for a, b in zip(pts, want)))
    if skinned == 0:
        fails.append("no skinned mesh found")
    tol = (expect or {}).get("tolerance_m", 1e-4)
    if expect is not None and worst > tol:
        fails.append(f"UsdSkel points differ from ours by up to {worst * 1000:.4f} mm (tolerance {tol * 1000} mm)")
    report = {"ok": not fails, "fails": fails[:40], "validators": len(validators), "skinned_meshes": skinned, "worst_mm": worst * 1000}
    print("DENSEBODY_REPORT " + json.dumps(report))
    sys.exit(0 if not fails else 1)


if __name__ == "__main__":
    main()
