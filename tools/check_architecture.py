#!/usr/bin/env python3
"""CI check (.ci/run): ARCHITECTURE.md's crate table matches `cargo metadata`.

The table must list exactly the workspace's crates, in an order where each crate
comes after every densebody crate it depends on, and each row's last column
("may depend on") must name exactly the crate's normal (non-dev, non-build)
densebody dependencies: short names (`body`, `uvmap`, ...) separated by commas,
with remarks in parentheses ignored; `none` for no dependency; `all of the above`
for every crate listed before it. Exit 1 with the differences, else 0.
"""

import json
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PREFIX = "densebody-"


def table_rows(text):
    """(crate, [dependency short names] or the 'all' marker) per row of the table
    under '## Crates'."""
    section = text.split("\n## Crates", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        m = re.fullmatch(r"`(densebody-[a-z0-9-]+)`", cells[0]) if line.startswith("|") else None
        if not m:
            continue
        deps = re.sub(r"\([^)]*\)", "", cells[-1]).strip()
        if deps == "all of the above":
            rows.append((m.group(1), None))
        elif deps == "none":
            rows.append((m.group(1), []))
        else:
            rows.append((m.group(1), [d.strip() for d in deps.split(",") if d.strip()]))
    return rows


def workspace_deps():
    """{crate: set of its normal densebody dependencies} from cargo metadata."""
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps", "--offline"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    meta = json.loads(out)
    members = set(meta["workspace_members"])
    deps = {}
    for pkg in meta["packages"]:
        if pkg["id"] not in members:
            continue
        deps[pkg["name"]] = {
            d["name"] for d in pkg["dependencies"]
            if d["name"].startswith(PREFIX) and d["kind"] is None and d["name"] != pkg["name"]
        }
    return deps


def short(names):
    """`densebody-body`, `densebody-uvmap` -> 'body, uvmap'."""
    return ", ".join(sorted(d[len(PREFIX):] for d in names)) or "none"


def main():
    with open(os.path.join(ROOT, "ARCHITECTURE.md"), encoding="utf-8") as f:
        rows = table_rows(f.read())
    actual = workspace_deps()
    errors = []
    listed = [name for name, _ in rows]
    for name in sorted(set(actual) - set(listed)):
        errors.append(f"{name}: a workspace crate missing from the table")
    for name in sorted(set(listed) - set(actual)):
        errors.append(f"{name}: in the table but not a workspace crate")
    seen = []
    for name, deps in rows:
        if name in actual:
            want = set(seen) if deps is None else {PREFIX + d for d in deps}
            have = actual[name]
            if want != have:
                errors.append(f"{name}: the table says it depends on {short(want)}, "
                              f"Cargo.toml on {short(have)}")
            later = sorted(d for d in have if d not in seen)
            if later:
                errors.append(f"{name}: depends on {', '.join(later)}, listed after it "
                              "(the table goes from the bottom up)")
        seen.append(name)
    for e in errors:
        print(f"ARCHITECTURE.md: {e}", file=sys.stderr)
    if errors:
        return 1
    print(f"ARCHITECTURE.md: crate table matches cargo metadata ({len(rows)} crates)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
