#!/usr/bin/env python3
"""ctest eval.references_small: aero2-eval --references wrote references.json with a preview limit on every row,
and `preview` meets issue 29's goal on each (within 1.15x of the preview limit, or within 0.1 deg of it where
that limit is below 0.5 deg)."""
import json
import sys

rows = json.load(open(sys.argv[1]))
found = 0
for row in rows:
    limit = row["preview_limit_deg"]
    assert row["preview_converged"], row
    for result in row["results"]:
        if result["controller"] != "preview":
            continue
        found += 1
        error = result["mean_abs_error_deg"]
        goal = limit + 0.1 if limit < 0.5 else 1.15 * limit
        print(f"{row['reference']}: preview {error:.3f} deg, preview limit {limit:.3f} deg, goal {goal:.3f} deg")
        if error > goal:
            sys.exit(f"{row['reference']}: preview misses the goal")
if found != len(rows) or found < 2:
    sys.exit(f"expected preview on every row ({len(rows)}), found {found}")
