#!/usr/bin/env python3
"""Compares two metric JSON files in the ``eval --json`` layout ({"<seq>": {...}, ..., "COMBINED": {...}}).

Every sequence and COMBINED must be present in both; every key of the DESIGN §8 list must be present in
both rows; fractions must agree within --tol (default 1e-6, absolute); counts must be JSON integers and
equal. ``null`` (an undefined value, e.g. OSPA with no GT and no tracker ids) only equals ``null`` or NaN.
Keys outside the list are ignored. A file holding {"error": ...} fails.

Usage:
  compare.py EXPECTED.json ACTUAL.json [--tol 1e-6]        # exit 1 on any difference
  compare.py --batch DIR [--expected ref.json] [--actual rust.json]
      compares DIR/*/EXPECTED with DIR/*/ACTUAL, prints each failing set and "N passed, M failed"
"""

import argparse
import json
import math
import os
import sys

FLOAT_KEYS = ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr", "MOTA", "MOTP",
              "IDF1", "IDP", "IDR", "OSPA"]
COUNT_KEYS = ["IDSW", "Frag", "MT", "PT", "ML", "CLR_TP", "CLR_FN", "CLR_FP", "IDTP", "IDFN", "IDFP"]
KEYS = FLOAT_KEYS + COUNT_KEYS


def load(path):
    """Read a JSON file; return (object, problem or None)."""
    try:
        with open(path) as f:
            return json.load(f), None
    except FileNotFoundError:
        return None, f"{path}: file missing"
    except (OSError, ValueError) as err:
        return None, f"{path}: unreadable JSON ({err})"


def is_undefined(v):
    return v is None or (isinstance(v, float) and math.isnan(v))


def compare_value(key, want, have, tol):
    """None if equal, else a description of the difference."""
    if key in COUNT_KEYS:
        if not (isinstance(have, int) and not isinstance(have, bool)):
            return f"expected integer {want}, got {have!r} (not a JSON integer)"
        return None if have == want else f"expected {want}, got {have} (diff {have - want:+d})"
    if is_undefined(want) or is_undefined(have):
        return None if is_undefined(want) and is_undefined(have) else f"expected {want!r}, got {have!r}"
    if not isinstance(have, (int, float)) or isinstance(have, bool):
        return f"expected {want!r}, got {have!r} (not a number)"
    diff = have - want
    return None if abs(diff) <= tol else f"expected {want:.10f}, got {have:.10f} (diff {diff:+.3e})"


def compare(expected, actual, tol):
    """List of difference lines ("<row> <key>: ...") between two parsed result objects."""
    problems = []
    for label, obj in (("expected", expected), ("actual", actual)):
        if not isinstance(obj, dict):
            return [f"{label}: not a JSON object"]
        if "error" in obj:
            problems.append(f"{label}: error: {obj['error']}")
    if problems:
        return problems
    for row in sorted(set(expected) | set(actual)):
        if row not in actual:
            problems.append(f"{row}: row missing in actual")
            continue
        if row not in expected:
            problems.append(f"{row}: unexpected row in actual")
            continue
        for key in KEYS:
            if key not in expected[row]:
                problems.append(f"{row} {key}: key missing in expected")
            elif key not in actual[row]:
                problems.append(f"{row} {key}: key missing in actual")
            else:
                diff = compare_value(key, expected[row][key], actual[row][key], tol)
                if diff:
                    problems.append(f"{row} {key}: {diff}")
    return problems


def compare_files(expected_path, actual_path, tol):
    expected, err_e = load(expected_path)
    actual, err_a = load(actual_path)
    if err_e or err_a:
        return [e for e in (err_e, err_a) if e]
    return compare(expected, actual, tol)


def run_batch(root, expected_name, actual_name, tol):
    sets = sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)))
    failed = 0
    for name in sets:
        problems = compare_files(os.path.join(root, name, expected_name), os.path.join(root, name, actual_name),
                                 tol)
        if problems:
            failed += 1
            print(f"MISMATCH {name}: {len(problems)} difference(s)")
            for p in problems[:20]:
                print(f"  {p}")
            if len(problems) > 20:
                print(f"  ... {len(problems) - 20} more")
    if not sets:
        print(f"no sets under {root}")
        return 1
    print(f"{len(sets) - failed} passed, {failed} failed")
    return 1 if failed else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="*", metavar="JSON", help="EXPECTED.json ACTUAL.json")
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--batch", metavar="DIR")
    ap.add_argument("--expected", default="ref.json")
    ap.add_argument("--actual", default="rust.json")
    a = ap.parse_args()
    if a.batch:
        sys.exit(run_batch(a.batch, a.expected, a.actual, a.tol))
    if len(a.files) != 2:
        ap.error("give EXPECTED.json and ACTUAL.json, or --batch DIR")
    problems = compare_files(a.files[0], a.files[1], a.tol)
    for p in problems:
        print(p)
    print("identical within tolerance" if not problems else f"{len(problems)} difference(s)")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
