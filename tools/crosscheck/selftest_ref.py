#!/usr/bin/env python3
"""Checks trackeval_ref.py against the hand-computed vectors of the MOT evaluation reference notes (§4.3)
and, when a folder with the TUD-Campus / TUD-Stadtmitte files is given, against their golden values (§4.2).

Usage: selftest_ref.py [--tud DIR]   (DIR/TUD-Campus/{gt,test}.txt, DIR/TUD-Stadtmitte/{gt,test}.txt,
                                     as shipped in the motmetrics 1.4.0 wheel under motmetrics/data)
Prints one line per check and exits non-zero if any fails.
"""

import argparse
import os
import shutil
import sys
import tempfile

import trackeval_ref

# SEQA: GT id 1 frames 1-3; tracker id 1 frames 1-2, id 2 frame 3 (one id switch).
# SEQB: GT id 1 frames 1-2; tracker id 7 with IoU exactly 0.5 then 1, id 8 a far FP in frame 2.
# SEQC: tracker file empty.  SEQD: GT file empty, one tracker box.  SEQE: both files empty.
HAND = {
    "SEQA": (3, ["1,1,0,0,10,10,1,-1,-1,-1", "2,1,0,0,10,10,1,-1,-1,-1", "3,1,0,0,10,10,1,-1,-1,-1"],
             ["1,1,0,0,10,10,1,-1,-1,-1", "2,1,0,0,10,10,1,-1,-1,-1", "3,2,0,0,10,10,1,-1,-1,-1"]),
    "SEQB": (2, ["1,1,0,0,10,10,1,-1,-1,-1", "2,1,0,0,10,10,1,-1,-1,-1"],
             ["1,7,0,0,10,5,1,-1,-1,-1", "2,7,0,0,10,10,1,-1,-1,-1", "2,8,100,100,10,10,1,-1,-1,-1"]),
    "SEQC": (2, ["1,1,0,0,10,10,1,-1,-1,-1", "2,1,0,0,10,10,1,-1,-1,-1"], []),
    "SEQD": (2, [], ["1,5,0,0,10,10,1,-1,-1,-1"]),
    "SEQE": (2, [], []),
}

# (sequences in the set, row, {key: expected}) -- values from the reference notes §2, §4.2, §4.3; SEQE's
# OSPA 0 is the OSPA definition's value for two empty sets (see trackeval_ref.OSPA2).
HAND_EXPECT = [
    (["SEQA"], "SEQA", {"HOTA": 0.7453559925, "AssA": 5 / 9, "AssRe": 5 / 9, "AssPr": 1.0, "DetA": 1.0,
                        "MOTA": 2 / 3, "IDSW": 1, "Frag": 0, "MT": 1, "IDTP": 2, "IDFN": 1, "IDFP": 1,
                        "IDF1": 2 / 3, "OSPA": 0.666667}),
    (["SEQB"], "SEQB", {"HOTA": 0.5664758958, "MOTA": 0.5, "MOTP": 0.75, "IDF1": 0.8, "OSPA": 0.625}),
    (["SEQA", "SEQB"], "COMBINED", {"HOTA": 0.6646348397, "DetA": 0.7092731830, "AssA": 0.6228070175,
                                    "MOTA": 0.6, "MOTP": 0.9, "IDF1": 0.7272727273, "OSPA": 0.645833}),
    (["SEQC"], "SEQC", {"HOTA": 0.0, "LocA": 1.0, "MOTA": 0.0, "ML": 1, "IDFN": 2, "OSPA": 1.0}),
    (["SEQD"], "SEQD", {"HOTA": 0.0, "MOTA": 0.0, "IDFP": 1, "OSPA": 1.0}),
    (["SEQD"], "COMBINED", {"MOTA": -1.0}),
    (["SEQA", "SEQE"], "SEQE", {"HOTA": 0.0, "LocA": 1.0, "CLR_FN": 0, "CLR_FP": 0, "OSPA": 0.0}),
    (["SEQA", "SEQE"], "COMBINED", {"HOTA": 0.7453559925, "MOTA": 2 / 3, "OSPA": 0.333333}),
]

TUD_EXPECT = {
    "TUD-Campus": {"IDF1": 0.557659, "IDP": 0.729730, "IDR": 0.451253, "MOTA": 0.526462, "IDSW": 7, "Frag": 7,
                   "MT": 1, "PT": 6, "ML": 1, "CLR_FP": 13, "CLR_FN": 150, "MOTP": 0.722799,
                   "HOTA": 0.3913974378, "DetA": 0.4180470301, "AssA": 0.3691206812, "LocA": 0.7700522270,
                   "DetRe": 0.4415774813, "DetPr": 0.7140825036, "AssRe": 0.3832249139, "AssPr": 0.7540497766,
                   "OSPA": 0.780124},
    "TUD-Stadtmitte": {"IDF1": 0.644619, "IDP": 0.819760, "IDR": 0.531142, "MOTA": 0.564014, "IDSW": 7,
                       "Frag": 6, "MT": 5, "PT": 4, "ML": 1, "CLR_FP": 45, "CLR_FN": 452, "MOTP": 0.654096,
                       "HOTA": 0.3978490170, "DetA": 0.3922675724, "AssA": 0.4088407518, "LocA": 0.7375211772,
                       "OSPA": 0.675074},
    "COMBINED": {"IDF1": 0.624296, "IDP": 0.799176, "IDR": 0.512211, "MOTA": 0.555116, "IDSW": 14, "Frag": 13,
                 "MT": 6, "PT": 10, "ML": 2, "CLR_FP": 58, "CLR_FN": 602, "MOTP": 0.669823,
                 "HOTA": 0.3999570913, "DetA": 0.3976832912, "AssA": 0.4124495298, "LocA": 0.7324802581,
                 "OSPA": 0.727599},
}


def write_seq(root, name, length, gt, pred):
    os.makedirs(os.path.join(root, "gt", name, "gt"))
    with open(os.path.join(root, "gt", name, "seqinfo.ini"), "w") as f:
        f.write(f"[Sequence]\nname={name}\nseqLength={length}\n")
    with open(os.path.join(root, "gt", name, "gt", "gt.txt"), "w") as f:
        f.write("".join(line + "\n" for line in gt))
    os.makedirs(os.path.join(root, "pred"), exist_ok=True)
    with open(os.path.join(root, "pred", name + ".txt"), "w") as f:
        f.write("".join(line + "\n" for line in pred))


def check(label, got, expected):
    """Compare with the precision the expected value is written to; returns the number of failures."""
    failures = 0
    for key, want in expected.items():
        have = got[key]
        digits = len(repr(want).split(".")[1]) if isinstance(want, float) and "." in repr(want) else 0
        tol = 1e-9 if digits >= 10 else 0.6 * 10.0 ** -digits if digits else 1e-12
        ok = have == want if isinstance(want, int) else abs(have - want) <= tol
        failures += not ok
        if not ok:
            print(f"FAIL {label} {key}: expected {want}, got {have}")
    print(f"{'ok  ' if not failures else 'FAIL'} {label}")
    return failures


def hand_checks(scratch):
    failures = 0
    for n, (seqs, row, expected) in enumerate(HAND_EXPECT):
        root = os.path.join(scratch, f"hand{n}")
        for s in seqs:
            write_seq(root, s, *HAND[s])
        got = trackeval_ref.evaluate(os.path.join(root, "gt"), os.path.join(root, "pred"), "none")
        failures += check(f"{'+'.join(seqs)} {row}", got[row], expected)
    return failures


def read_lines(path):
    with open(path) as f:
        return f.read().splitlines()


def tud_checks(tud_dir, scratch):
    root = os.path.join(scratch, "tud")
    for name in ("TUD-Campus", "TUD-Stadtmitte"):
        gt, pred = (read_lines(os.path.join(tud_dir, name, f)) for f in ("gt.txt", "test.txt"))
        length = max(int(float(line.split(",")[0])) for line in gt + pred if line.strip())
        write_seq(root, name, length, gt, pred)
    got = trackeval_ref.evaluate(os.path.join(root, "gt"), os.path.join(root, "pred"), "none")
    return sum(check(f"TUD {row}", got[row], expected) for row, expected in TUD_EXPECT.items())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tud", help="folder with TUD-Campus/ and TUD-Stadtmitte/ (gt.txt, test.txt)")
    a = ap.parse_args()
    scratch = tempfile.mkdtemp(prefix="xc-selftest-")
    try:
        failures = hand_checks(scratch) + (tud_checks(a.tud, scratch) if a.tud else 0)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
