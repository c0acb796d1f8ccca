#!/usr/bin/env python3
"""Shrinks a set on which ``eval`` and the reference disagree to a small case that still disagrees.

Removes whole sequences, then chunks of lines (halves, quarters, ... single lines) from every gt.txt and
result file, keeping a removal whenever at least one metric that differed at the start still differs.
Writes the result to OUT (gt/, pred/, preproc, ref.json, rust.json, diff.txt).

Usage: minimize.py SET_DIR OUT_DIR --eval PATH/TO/eval [--tol 1e-6]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import compare
import trackeval_ref


def read_set(set_dir):
    """{seq: {"gt": [lines], "pred": [lines] | None, "ini": text}} and the preprocessing mode."""
    seqs = {}
    for seq in trackeval_ref.list_sequences(os.path.join(set_dir, "gt")):
        base = os.path.join(set_dir, "gt", seq)
        pred_path = os.path.join(set_dir, "pred", seq + ".txt")
        seqs[seq] = {"gt": read_lines(os.path.join(base, "gt", "gt.txt")),
                     "pred": read_lines(pred_path) if os.path.isfile(pred_path) else None,
                     "ini": open_text(os.path.join(base, "seqinfo.ini"))}
    return seqs, trackeval_ref.read_preproc(set_dir)


def open_text(path):
    with open(path) as f:
        return f.read()


def read_lines(path):
    return [line for line in open_text(path).splitlines() if line.strip()]


def write_set(out, seqs, preproc):
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(os.path.join(out, "pred"))
    with open(os.path.join(out, "preproc"), "w") as f:
        f.write(preproc + "\n")
    for seq, s in seqs.items():
        os.makedirs(os.path.join(out, "gt", seq, "gt"))
        with open(os.path.join(out, "gt", seq, "seqinfo.ini"), "w") as f:
            f.write(s["ini"])
        with open(os.path.join(out, "gt", seq, "gt", "gt.txt"), "w") as f:
            f.write("".join(line + "\n" for line in s["gt"]))
        if s["pred"] is not None:
            with open(os.path.join(out, "pred", seq + ".txt"), "w") as f:
                f.write("".join(line + "\n" for line in s["pred"]))


def differing_keys(problems):
    return {p.split(":")[0].split()[-1] for p in problems}


class Case:
    """Evaluates candidate sets with both evaluators."""

    def __init__(self, eval_bin, preproc, tol, scratch):
        self.eval_bin, self.preproc, self.tol, self.scratch = eval_bin, preproc, tol, scratch
        self.pass_preproc = eval_has_preproc(eval_bin)

    def run(self, seqs):
        """(problems, reference result, eval result) for the candidate."""
        d = os.path.join(self.scratch, "cand")
        write_set(d, seqs, self.preproc)
        try:
            ref = trackeval_ref.evaluate(os.path.join(d, "gt"), os.path.join(d, "pred"), self.preproc)
        except Exception as err:  # a candidate the reference rejects is simply not kept
            ref = {"error": str(err)}
        out = os.path.join(self.scratch, "rust.json")
        cmd = [self.eval_bin, "--gt", os.path.join(d, "gt"), "--pred", os.path.join(d, "pred"), "--json", out]
        if self.pass_preproc:
            cmd[1:1] = ["--preproc", self.preproc]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            got = {"error": (proc.stderr or proc.stdout).strip().splitlines()[-1:]}
        else:
            with open(out) as f:
                got = json.load(f)
        return compare.compare(ref, got, self.tol), ref, got


def eval_has_preproc(eval_bin):
    proc = subprocess.run([eval_bin, "--help"], capture_output=True, text=True)
    return "--preproc" in proc.stdout + proc.stderr


def shrink(case, seqs, target):
    """Greedy removal keeping any of the ``target`` keys in disagreement."""

    def still_fails(cand):
        if not cand:
            return False
        problems, ref, _ = case.run(cand)
        return "error" not in ref and bool(differing_keys(problems) & target)

    for seq in list(seqs):
        cand = {k: v for k, v in seqs.items() if k != seq}
        if still_fails(cand):
            seqs = cand
    for seq in list(seqs):
        for field in ("gt", "pred"):
            chunk = max(1, len(seqs[seq][field] or []) // 2)
            while chunk >= 1:
                i = 0
                while i < len(seqs[seq][field] or []):
                    lines = seqs[seq][field]
                    cand = {**seqs, seq: {**seqs[seq], field: lines[:i] + lines[i + chunk:]}}
                    if still_fails(cand):
                        seqs = cand
                    else:
                        i += chunk
                chunk //= 2
    return seqs


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("set_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--eval", required=True, dest="eval_bin")
    ap.add_argument("--tol", type=float, default=1e-6)
    a = ap.parse_args()
    seqs, preproc = read_set(a.set_dir)
    scratch = tempfile.mkdtemp(prefix="xc-min-")
    try:
        case = Case(os.path.abspath(a.eval_bin), preproc, a.tol, scratch)
        problems, _, _ = case.run(seqs)
        target = differing_keys(problems)
        if not problems:
            sys.exit(f"{a.set_dir}: no disagreement to minimise")
        seqs = shrink(case, seqs, target)
        problems, ref, got = case.run(seqs)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    write_set(a.out_dir, seqs, preproc)
    trackeval_ref.write_json(os.path.join(a.out_dir, "ref.json"), ref)
    with open(os.path.join(a.out_dir, "rust.json"), "w") as f:
        json.dump(got, f, indent=1, sort_keys=True)
    with open(os.path.join(a.out_dir, "diff.txt"), "w") as f:
        f.write("".join(p + "\n" for p in problems))
    n_lines = sum(len(s["gt"]) + len(s["pred"] or []) for s in seqs.values())
    print(f"{a.out_dir}: {len(seqs)} sequence(s), {n_lines} line(s); differences:")
    print("\n".join(problems))


if __name__ == "__main__":
    main()
