"""Every difference between two metrics.json files of ``hiform reproduce``: changed values and
removed keys, and the new keys (by path pattern); wall times and timestamps aside.

    python scripts/metrics_json_diff.py OLD/metrics.json NEW/metrics.json
"""

import json
import re
import sys

IGNORE = re.compile(r"(wall_time_s|wall_s|created_utc|total_wall_time_s|job_wall_time_s|out_dir)")


def main(old_path: str, new_path: str) -> int:
    with open(old_path) as f:
        old = json.load(f)
    with open(new_path) as f:
        new = json.load(f)
    changed, removed, added = [], [], set()

    def walk(a, b, path):
        if IGNORE.search(path):
            return
        if isinstance(a, dict) and isinstance(b, dict):
            for k in a:
                if k not in b:
                    removed.append(f"{path}.{k}")
                else:
                    walk(a[k], b[k], f"{path}.{k}")
            for k in b:
                if k not in a:
                    added.add(re.sub(r"\.(lqr-i|smc-pd)/[^.]*", ".<run>", f"{path}.{k}"))
        elif isinstance(a, list) and isinstance(b, list):
            if path == ".checks":
                for i, c in enumerate(a):
                    walk(c, b[i], f"{path}[{i}]")
                added.add(f"{path}[{len(a)}:{len(b)}] ({len(b) - len(a)} new checks)")
                return
            if len(a) != len(b):
                changed.append((path, f"len {len(a)} -> {len(b)}"))
            for i, (x, y) in enumerate(zip(a, b)):
                walk(x, y, f"{path}[{i}]")
        elif a != b:
            changed.append((path, a, b))

    walk(old, new, "")
    print("changed:", len(changed))
    for c in changed[:40]:
        print("  ", c)
    print("removed:", removed)
    print("added:")
    for a in sorted(added):
        print("  ", a)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
