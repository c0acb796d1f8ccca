#!/usr/bin/env python3
"""Reference metrics for the evaluator cross-check: TrackEval (PyPI trackeval 1.3.0) plus OSPA(2).

HOTA, CLEAR and Identity come from TrackEval's own ``Evaluator`` and ``MotChallenge2DBox`` dataset
(Python API, BENCHMARK=MOT15 without preprocessing for ``--preproc none``, MOT17 with preprocessing for
``--preproc mot17``). OSPA(2) is computed as the JRDB toolkit's TrackEval metric defines it (c = 1, p = 1,
d = 1 - IoU averaged over the union of the two tracks' frames, Hungarian over tracks; combined as the
unweighted mean over sequences), run by the same Evaluator on the same preprocessed data.

The JSON written has the layout of ``eval --json``: ``{"<seq>": {...}, ..., "COMBINED": {...}}`` with the
keys HOTA DetA AssA LocA DetRe DetPr AssRe AssPr (means over the 19 alphas) MOTA MOTP IDSW Frag MT PT ML
CLR_TP CLR_FN CLR_FP IDF1 IDP IDR IDTP IDFN IDFP OSPA, fractions as floats and counts as integers.
A sequence without any GT track and any tracker track gets OSPA 0, the value of the OSPA definition
(the JRDB code divides 0 by 0 there; ``--ospa-empty nan`` reproduces that, written as null).

A missing result file is scored as an empty tracker output: TrackEval itself refuses a missing file, so
the driver evaluates a temporary copy of the result folder in which missing files are empty.

Usage:
  trackeval_ref.py --gt GT --pred PRED [--preproc none|mot17] [--no-ospa] [--ospa-empty zero|nan]
                   [--json OUT]
  trackeval_ref.py --batch DIR      # every DIR/*/ made by gen_random.py: writes DIR/*/ref.json
"""

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import tempfile

import numpy as np
from scipy.optimize import linear_sum_assignment

with open(os.devnull, "w") as _quiet, contextlib.redirect_stdout(_quiet):  # import-time warnings
    import trackeval
    from trackeval.metrics._base_metric import _BaseMetric

HOTA_KEYS = ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr"]
CLEAR_FLOAT_KEYS = ["MOTA", "MOTP"]
CLEAR_INT_KEYS = ["IDSW", "Frag", "MT", "PT", "ML", "CLR_TP", "CLR_FN", "CLR_FP"]
ID_FLOAT_KEYS = ["IDF1", "IDP", "IDR"]
ID_INT_KEYS = ["IDTP", "IDFN", "IDFP"]


class OSPA2(_BaseMetric):
    """Track-level OSPA(2), c = 1, p = 1, base distance 1 - IoU (JRDB toolkit tracking evaluation).

    With no GT track and no tracker track the JRDB code computes 0/0 (NaN, which then also makes the
    mean over sequences NaN). ``empty_is_zero`` uses the value of the OSPA definition instead,
    d(X, Y) = 0 when both sets are empty (Schuhmacher, Vo & Vo, IEEE TSP 56(8), 2008).
    """

    def __init__(self, empty_is_zero=True):
        super().__init__()
        self.empty_is_zero = empty_is_zero
        self.float_fields = ["OSPA", "OSPA_CARD", "OSPA_LOC"]
        self.fields = self.float_fields
        self.summary_fields = self.fields

    def eval_sequence(self, data):
        n_gt, n_trk = data["num_gt_ids"], data["num_tracker_ids"]
        dist_sum = np.zeros((n_gt, n_trk))
        span = np.zeros((n_gt, n_trk))  # frames in which at least one of the two tracks exists
        for gt_ids, trk_ids, sim in zip(data["gt_ids"], data["tracker_ids"], data["similarity_scores"]):
            gt_present = np.zeros(n_gt, bool)
            gt_present[gt_ids] = True
            trk_present = np.zeros(n_trk, bool)
            trk_present[trk_ids] = True
            either = gt_present[:, None] | trk_present[None, :]
            frame_dist = either.astype(float)  # exactly one present: cutoff distance 1
            frame_dist[np.ix_(gt_ids, trk_ids)] = 1.0 - sim
            dist_sum += frame_dist
            span += either
        dist = dist_sum / np.where(span == 0, 1, span)
        rows, cols = linear_sum_assignment(dist)
        cost = float(dist[rows, cols].sum())
        size = max(n_gt, n_trk)
        if size == 0:  # the JRDB code divides 0 by 0 here; the OSPA definition says 0
            value = 0.0 if self.empty_is_zero else math.nan
            return {"OSPA": value, "OSPA_CARD": value, "OSPA_LOC": value}
        card = abs(n_gt - n_trk)
        return {"OSPA": (card + cost) / size, "OSPA_CARD": card / size, "OSPA_LOC": cost / size}

    def combine_sequences(self, all_res):
        return {f: sum(r[f] for r in all_res.values()) / len(all_res) for f in self.fields}

    def combine_classes_class_averaged(self, all_res, ignore_empty_classes=False):
        return self.combine_sequences(all_res)

    def combine_classes_det_averaged(self, all_res):
        return self.combine_sequences(all_res)


def list_sequences(gt_root):
    return sorted(d for d in os.listdir(gt_root) if os.path.isfile(os.path.join(gt_root, d, "gt", "gt.txt")))


def tracker_folder(pred_dir, seqs, scratch):
    """A copy of the result folder (symlinks) where each missing ``<seq>.txt`` is an empty file."""
    trackers = os.path.join(scratch, "trackers")
    data = os.path.join(trackers, "pred")
    os.makedirs(data)
    for seq in seqs:
        src = os.path.join(pred_dir, seq + ".txt")
        dst = os.path.join(data, seq + ".txt")
        if os.path.isfile(src):
            os.symlink(os.path.abspath(src), dst)
        else:
            open(dst, "w").close()
    return trackers


def evaluate(gt_root, pred_dir, preproc, ospa=True, ospa_empty="zero"):
    """Run TrackEval (+ OSPA(2) unless ``ospa`` is False) on one set; returns the JSON-ready dict.

    ``ospa_empty``: "zero" (the OSPA definition) or "nan" (the JRDB code) for a sequence without tracks.
    """
    gt_root = os.path.abspath(gt_root)
    seqs = list_sequences(gt_root)
    if not seqs:
        raise RuntimeError(f"no sequences with gt/gt.txt under {gt_root}")
    scratch = tempfile.mkdtemp(prefix="xc-ref-")
    try:
        ec = trackeval.Evaluator.get_default_eval_config()
        ec.update(USE_PARALLEL=False, PRINT_RESULTS=False, PRINT_CONFIG=False, TIME_PROGRESS=False,
                  OUTPUT_SUMMARY=False, OUTPUT_DETAILED=False, PLOT_CURVES=False, LOG_ON_ERROR=None)
        dc = trackeval.datasets.MotChallenge2DBox.get_default_dataset_config()
        dc.update(GT_FOLDER=gt_root, TRACKERS_FOLDER=tracker_folder(pred_dir, seqs, scratch),
                  TRACKERS_TO_EVAL=["pred"], TRACKER_SUB_FOLDER="", OUTPUT_FOLDER=os.path.join(scratch, "out"),
                  SKIP_SPLIT_FOL=True, SEQ_INFO={s: None for s in seqs},  # None: seqLength from seqinfo.ini
                  BENCHMARK="MOT17" if preproc == "mot17" else "MOT15", DO_PREPROC=(preproc == "mot17"),
                  PRINT_CONFIG=False)
        metrics = [trackeval.metrics.HOTA(),
                   trackeval.metrics.CLEAR({"THRESHOLD": 0.5, "PRINT_CONFIG": False}),
                   trackeval.metrics.Identity({"THRESHOLD": 0.5, "PRINT_CONFIG": False})]
        if ospa:
            metrics.append(OSPA2(empty_is_zero=(ospa_empty == "zero")))
        with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet), np.errstate(all="ignore"):
            res, msg = trackeval.Evaluator(ec).evaluate([trackeval.datasets.MotChallenge2DBox(dc)], metrics)
        if msg["MotChallenge2DBox"]["pred"] != "Success":
            raise RuntimeError(str(msg["MotChallenge2DBox"]["pred"]))
        out = {}
        for seq, by_cls in res["MotChallenge2DBox"]["pred"].items():
            out["COMBINED" if seq == "COMBINED_SEQ" else seq] = row(by_cls["pedestrian"])
        return out
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def row(r):
    """One sequence's (or COMBINED's) metrics under the eval JSON keys."""
    h, c, i = r["HOTA"], r["CLEAR"], r["Identity"]
    out = {k: float(np.mean(h[k])) for k in HOTA_KEYS}
    out.update({k: float(c[k]) for k in CLEAR_FLOAT_KEYS})
    out.update({k: int(c[k]) for k in CLEAR_INT_KEYS})
    out.update({k: float(i[k]) for k in ID_FLOAT_KEYS})
    out.update({k: int(i[k]) for k in ID_INT_KEYS})
    if "OSPA2" in r:
        ospa = float(r["OSPA2"]["OSPA"])
        out["OSPA"] = None if math.isnan(ospa) else ospa
    return out


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")


def read_preproc(set_dir):
    path = os.path.join(set_dir, "preproc")
    if not os.path.isfile(path):
        return "none"
    return open(path).read().strip()


def run_batch(root):
    """Evaluate every set folder under ``root``; a TrackEval failure is recorded as {"error": ...}."""
    sets = sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d, "gt")))
    for name in sets:
        set_dir = os.path.join(root, name)
        try:
            result = evaluate(os.path.join(set_dir, "gt"), os.path.join(set_dir, "pred"), read_preproc(set_dir))
        except Exception as err:  # recorded so compare.py reports the set as failed
            result = {"error": f"{type(err).__name__}: {err}"}
        write_json(os.path.join(set_dir, "ref.json"), result)
    print(f"reference: {len(sets)} sets evaluated under {root}", file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gt", help="MOTChallenge gt root: GT/<seq>/gt/gt.txt + GT/<seq>/seqinfo.ini")
    ap.add_argument("--pred", help="folder of <seq>.txt result files")
    ap.add_argument("--preproc", choices=["none", "mot17"], default="none")
    ap.add_argument("--json", help="output file (default: stdout)")
    ap.add_argument("--batch", help="folder of sets made by gen_random.py")
    ap.add_argument("--no-ospa", action="store_true", help="TrackEval metrics only (for timing TrackEval alone)")
    ap.add_argument("--ospa-empty", choices=["zero", "nan"], default="zero",
                    help="OSPA of a sequence without any track: 0 (OSPA definition) or NaN (JRDB code's 0/0)")
    a = ap.parse_args()
    if a.batch:
        run_batch(a.batch)
        return
    if not (a.gt and a.pred):
        ap.error("--gt and --pred are required without --batch")
    try:
        result = evaluate(a.gt, a.pred, a.preproc, ospa=not a.no_ospa, ospa_empty=a.ospa_empty)
    except Exception as err:
        sys.exit(f"trackeval_ref: {type(err).__name__}: {err}")
    if a.json:
        write_json(a.json, result)
    else:
        json.dump(result, sys.stdout, indent=1, sort_keys=True, allow_nan=False)
        print()


if __name__ == "__main__":
    main()
