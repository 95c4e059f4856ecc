#!/usr/bin/env python3
"""Builds the installable zip of the Blender add-on.

    python3 tools/build_addon.py [-o dist/densebody_importer-<version>.zip]

The zip holds one folder, densebody_importer/, with both the Blender 4.2+
extension manifest (blender_manifest.toml) and the legacy bl_info, so it installs
through Preferences > Add-ons > Install from Disk in either system. The file list
and timestamps are fixed, so the same sources give the same zip bytes.
"""

import argparse
import os
import re
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "blender_addon", "densebody_importer")


def version():
    text = open(os.path.join(PKG, "blender_manifest.toml"), encoding="utf-8").read()
    m = re.search(r'^version\s*=\s*"([^"]+)"', text, re.M)
    if not m:
        sys.exit("blender_manifest.toml has no version")
    return m.group(1)


def build(out):
    files = sorted(
        f for f in os.listdir(PKG) if (f.endswith(".py") or f == "blender_manifest.toml") and not f.startswith(".")
    )
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for f in files:
            info = zipfile.ZipInfo(f"densebody_importer/{f}", date_time=(2026, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            with open(os.path.join(PKG, f), "rb") as src:
                z.writestr(info, src.read())
    os.replace(tmp, out)
    return files


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=os.path.join(ROOT, "dist", f"densebody_importer-{version()}.zip"))
    args = ap.parse_args()
    files = build(args.output)
    print(f"{args.output}: {len(files)} files ({', '.join(files)})")


if __name__ == "__main__":
    main()
