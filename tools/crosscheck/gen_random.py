#!/usr/bin/env python3
"""Seeded generator of random MOTChallenge ground-truth/result sets for the evaluator cross-check.

Two modes:

* ``sets``  -- many small sets, each exercising edge cases: moving boxes, misses, id switches and swaps,
  false positives (single-frame and persistent), duplicate detections, boxes running past the image edge,
  frames without ground truth, frames without any tracker output, empty and missing files, shuffled lines,
  sequence lengths from 1 up, boxes with an IoU of exactly 0.5, class -1 (TUD style) or MOT17-style
  classes, zero-marked rows and distractors.
* ``large`` -- one big set for the benchmark (default 50 sequences x 1,000 frames x ~30 objects).

Layout of one set (what ``eval --gt SET/gt --pred SET/pred`` reads)::

    SET/gt/<seq>/gt/gt.txt
    SET/gt/<seq>/seqinfo.ini      ([Sequence] name, seqLength, imWidth, imHeight, ...)
    SET/pred/<seq>.txt            (may be absent: scored as an empty tracker output)
    SET/preproc                   ("none" or "mot17": the preprocessing the set is meant for)

Ids are unique within each frame, and every frame number lies in 1..seqLength, so every set is valid
input for both evaluators. Only the standard library is used.
"""

import argparse
import os
import random
from dataclasses import dataclass, field

# MOT17 class ids (TrackEval MotChallenge2DBox): 1 pedestrian; distractors 2, 7, 8, 12; others not evaluated.
PEDESTRIAN = 1
DISTRACTOR_CLASSES = (2, 7, 8, 12)
OTHER_CLASSES = (3, 4, 5, 6, 9, 10, 11, 13)


@dataclass
class Obj:
    """One ground-truth object: its class and a box per frame it is annotated in."""

    gt_id: int
    cls: int
    boxes: dict = field(default_factory=dict)  # frame -> [x, y, w, h]


@dataclass
class Knobs:
    """Per-sequence randomness of the simulated tracker."""

    p_miss: float  # chance a visible object is not reported in a frame
    p_burst: float  # chance a miss starts a run of misses
    noise: float  # box jitter, as a fraction of the box size
    p_switch: float  # chance per frame that an object's tracker id changes
    p_swap: float  # share of id changes that swap ids with another object
    fp_rate: float  # mean single-frame false positives per frame
    ghosts: int  # persistent false tracks
    p_dup: float  # chance of a second (duplicate) box on an object
    p_part: float  # chance a reported box is the top k/20 of the GT box (IoU on a threshold)
    p_empty_trk_frame: float  # chance a whole frame has no tracker output
    p_empty_gt_frame: float  # chance a whole frame has no ground truth
    p_trail: float  # chance a track continues a few frames after its object left
    p_flat: float  # chance a box (GT or tracker) is written with zero width or height


class IdPool:
    """Hands out fresh, never reused ids."""

    def __init__(self, rng, start):
        self.next = start
        self.rng = rng

    def fresh(self):
        self.next += self.rng.randint(1, 3)
        return self.next


def fmt_num(v, decimals):
    """Format a coordinate: repr (round-trips exactly) or a fixed number of decimals."""
    if decimals is None:
        return repr(float(v))
    if decimals == 0:
        return str(round(v))
    return f"{v:.{decimals}f}"


def fmt_exact(v, decimals):
    """Format with ``decimals`` when that is exact, else with repr (e.g. the top-part boxes)."""
    text = fmt_num(v, decimals)
    return text if float(text) == v else repr(float(v))


def round_box(box, decimals):
    """Round a box the way it will be written, so derived boxes are computed from the written values."""
    if decimals is None:
        return [float(v) for v in box]
    return [float(fmt_num(v, decimals)) for v in box]


@dataclass
class Layout:
    """Where objects start: ``edge_bias`` is the share starting at or past an image edge; with ``crowd``
    (a centre x, y in pixels) all the others start packed around that point, overlapping heavily."""

    edge_bias: float
    crowd: tuple = None


def simulate_objects(rng, length, width, height, n_objects, mode, layout, decimals, keep_population):
    """Move ``n_objects`` boxes through the image.

    With ``keep_population`` each of the ``n_objects`` slots is refilled by a newcomer whenever its object
    leaves, so about ``n_objects`` objects are in view in every frame.
    """
    objects = []
    ids = IdPool(rng, rng.randint(-1, 5))
    for _ in range(n_objects):
        start = 1 if keep_population else rng.randint(1, length)
        while start <= length:
            obj = move_object(rng, ids.fresh(), start, length, width, height, mode, layout, decimals,
                              keep_population)
            if obj.boxes:
                objects.append(obj)
            if not keep_population:
                break
            start = max(obj.boxes, default=start) + 1
    return objects


def move_object(rng, gt_id, start, length, width, height, mode, layout, decimals, long_lived):
    """One object entering at ``start``: a drifting box, sometimes starting past an image edge."""
    cls = PEDESTRIAN
    if mode == "mot17":
        r = rng.random()
        cls = PEDESTRIAN if r < 0.8 else (rng.choice(DISTRACTOR_CLASSES) if r < 0.9 else rng.choice(OTHER_CLASSES))
    obj = Obj(gt_id, cls)
    w = rng.uniform(0.02, 0.15) * width
    h = w * rng.uniform(1.5, 3.0)
    y = rng.uniform(-0.1 * h, height - 0.8 * h)
    vx, vy = rng.gauss(0, 0.01 * width), rng.gauss(0, 0.002 * height)
    if rng.random() < layout.edge_bias:
        x = rng.choice([rng.uniform(-w, 0.1 * width), rng.uniform(0.85 * width, width + 0.2 * w)])
    elif layout.crowd:
        x, y = rng.gauss(layout.crowd[0], 0.3 * w), rng.gauss(layout.crowd[1], 0.2 * h)
        vx, vy = vx / 4, vy / 4
    else:
        x = rng.uniform(0, width - w)
    if long_lived:
        duration = rng.randint(max(1, length // 10), length)
    else:
        duration = max(1, int(rng.expovariate(1.0 / max(1.0, 0.6 * length))))
    gaps = rng.random() < 0.3
    for t in range(start, min(length, start + duration - 1) + 1):
        if not (gaps and rng.random() < 0.1):  # occasional un-annotated frames (occlusion)
            obj.boxes[t] = round_box([x, y, w * rng.uniform(0.97, 1.03), h * rng.uniform(0.97, 1.03)], decimals)
        x, y = x + vx, y + vy
        vx += rng.gauss(0, 0.002 * width)
        w *= rng.uniform(0.98, 1.02)
        h *= rng.uniform(0.98, 1.02)
    return obj


def jitter(rng, box, noise, decimals):
    x, y, w, h = box
    s = noise * (w + h) / 2
    nw = max(1.0, w * (1 + rng.gauss(0, noise)))
    nh = max(1.0, h * (1 + rng.gauss(0, noise)))
    return round_box([x + rng.gauss(0, s), y + rng.gauss(0, s), nw, nh], decimals)


def random_box(rng, width, height, decimals):
    w = rng.uniform(0.02, 0.2) * width
    h = w * rng.uniform(1.0, 3.0)
    return round_box([rng.uniform(-0.1 * width, width), rng.uniform(-0.1 * height, height), w, h], decimals)


def top_part(rng, box):
    """The top k/20 of a box (k = 10 half the time): its IoU with the box lies on (or a rounding error off)
    an IoU threshold -- 0.5 for CLEAR/Identity, one of the HOTA alphas otherwise."""
    k = 10 if rng.random() < 0.5 else rng.randint(1, 19)
    x, y, w, h = box
    return [x, y, w, h * k / 20]


def flatten(rng, box, p):
    """With probability ``p``, the box with zero width or height (IoU 0 by TrackEval's area rule)."""
    if p <= 0 or rng.random() >= p:  # p = 0 draws nothing, so the benchmark set stays as it was
        return box
    x, y, w, h = box
    return [x, y, 0.0, h] if rng.random() < 0.5 else [x, y, w, 0.0]


class TrackerFrames:
    """Tracker output per frame, keeping ids unique within each frame."""

    def __init__(self, ids):
        self.frames = {}
        self.ids = ids

    def add(self, t, tid, box):
        """Add a box; on an id clash inside the frame, return the fresh id used instead."""
        frame = self.frames.setdefault(t, {})
        if tid in frame:
            tid = self.ids.fresh()
        frame[tid] = box
        return tid


def simulate_tracker(rng, objects, length, width, height, k: Knobs, decimals, mode):
    ids = IdPool(rng, rng.choice([-1, 50, 1000, 100000]))  # -1: the first id may be 0
    out = TrackerFrames(ids)
    cur = {o.gt_id: ids.fresh() for o in objects}
    if rng.random() < 0.3:  # tracker ids equal to the GT ids for some objects
        for o in objects:
            if rng.random() < 0.5 and all(o.gt_id != v for v in cur.values()):
                cur[o.gt_id] = o.gt_id
    in_burst = {o.gt_id: False for o in objects}
    tracked = [o for o in objects if mode != "mot17" or o.cls == PEDESTRIAN or rng.random() < 0.6]
    for t in range(1, length + 1):
        alive = [o for o in tracked if t in o.boxes]
        for o in alive:
            if rng.random() < k.p_switch:
                others = [p for p in alive if p is not o]
                if others and rng.random() < k.p_swap:
                    p = rng.choice(others)
                    cur[o.gt_id], cur[p.gt_id] = cur[p.gt_id], cur[o.gt_id]
                else:
                    cur[o.gt_id] = ids.fresh()
        for o in alive:
            if in_burst[o.gt_id]:
                in_burst[o.gt_id] = rng.random() < 0.7
                continue
            if rng.random() < k.p_miss:
                in_burst[o.gt_id] = rng.random() < k.p_burst
                continue
            gt = o.boxes[t]
            box = top_part(rng, gt) if rng.random() < k.p_part else jitter(rng, gt, k.noise, decimals)
            box = flatten(rng, box, k.p_flat)
            cur[o.gt_id] = out.add(t, cur[o.gt_id], box)
            if rng.random() < k.p_dup:
                out.add(t, ids.fresh(), jitter(rng, gt, max(0.05, k.noise), decimals))
        for o in tracked:  # a track that outlives its object for a few frames
            last = max(o.boxes)
            if last == t and last < length and rng.random() < k.p_trail:
                box = o.boxes[last]
                for dt in range(1, rng.randint(1, 4)):
                    if last + dt <= length:
                        box = jitter(rng, box, 0.05, decimals)
                        out.add(last + dt, cur[o.gt_id], box)
        for _ in range(poisson(rng, k.fp_rate)):
            out.add(t, ids.fresh(), random_box(rng, width, height, decimals))
    for _ in range(k.ghosts):
        add_ghost(rng, out, ids.fresh(), length, width, height, decimals)
    for t in list(out.frames):
        if rng.random() < k.p_empty_trk_frame:
            del out.frames[t]
    return out.frames


def add_ghost(rng, out, tid, length, width, height, decimals):
    """A persistent false track drifting across the image."""
    start = rng.randint(1, length)
    box = random_box(rng, width, height, decimals)
    vx = rng.gauss(0, 0.01 * width)
    for t in range(start, min(length, start + rng.randint(1, 30)) + 1):
        box = round_box([box[0] + vx, box[1], box[2], box[3]], decimals)
        tid = out.add(t, tid, box)


def poisson(rng, lam):
    """Small-lambda Poisson sample (Knuth)."""
    if lam <= 0:
        return 0
    limit, n, p = pow(2.718281828459045, -lam), 0, rng.random()
    while p > limit:
        n += 1
        p *= rng.random()
    return n


def random_knobs(rng):
    return Knobs(
        p_miss=rng.choice([0.0, 0.05, 0.2, 0.5]),
        p_burst=rng.uniform(0, 0.6),
        noise=rng.choice([0.0, 0.02, 0.05, 0.1, 0.2, 0.35]),
        p_switch=rng.choice([0.0, 0.01, 0.05, 0.15]),
        p_swap=rng.uniform(0, 1),
        fp_rate=rng.choice([0.0, 0.1, 0.5, 1.5]),
        ghosts=rng.choice([0, 0, 1, 3]),
        p_dup=rng.choice([0.0, 0.0, 0.05]),
        p_part=rng.choice([0.0, 0.0, 0.1]),
        p_empty_trk_frame=rng.choice([0.0, 0.0, 0.05, 0.2]),
        p_empty_gt_frame=rng.choice([0.0, 0.0, 0.05, 0.2]),
        p_trail=rng.choice([0.0, 0.2]),
        p_flat=rng.choice([0.0, 0.0, 0.0, 0.03]),
    )


def gt_lines(objects, length, mode, rng, k: Knobs, decimals):
    empty_frames = {t for t in range(1, length + 1) if rng.random() < k.p_empty_gt_frame}
    p_zero = rng.choice([0.0, 0.0, 0.05])
    lines = []
    for o in objects:
        zero_obj = mode == "mot17" and o.cls == PEDESTRIAN and rng.random() < 0.1
        for t, b in sorted(o.boxes.items()):
            if t in empty_frames:
                continue
            flag = 0 if (zero_obj or rng.random() < p_zero) else 1
            coords = ",".join(fmt_exact(v, decimals) for v in flatten(rng, b, k.p_flat))
            if mode == "mot17":
                lines.append(f"{t},{o.gt_id},{coords},{flag},{o.cls},{rng.random():.5f}")
            else:
                lines.append(f"{t},{o.gt_id},{coords},{flag},-1,-1,-1")
    return lines


def pred_lines(frames, decimals, rng):
    lines = []
    for t in sorted(frames):
        for tid, b in frames[t].items():
            coords = ",".join(fmt_exact(v, decimals) for v in b)
            lines.append(f"{t},{tid},{coords},{rng.random():.4f},-1,-1,-1")
    return lines


def write_seqinfo(path, name, length, width, height):
    with open(path, "w") as f:
        f.write(f"[Sequence]\nname={name}\nimDir=img1\nframeRate=30\nseqLength={length}\n"
                f"imWidth={width}\nimHeight={height}\nimExt=.jpg\n")


def write_sequence(set_dir, name, length, width, height, gt, pred):
    """Write one sequence; ``pred`` None means the result file is left out."""
    seq_dir = os.path.join(set_dir, "gt", name)
    os.makedirs(os.path.join(seq_dir, "gt"), exist_ok=True)
    write_seqinfo(os.path.join(seq_dir, "seqinfo.ini"), name, length, width, height)
    with open(os.path.join(seq_dir, "gt", "gt.txt"), "w") as f:
        f.write("".join(line + "\n" for line in gt))
    os.makedirs(os.path.join(set_dir, "pred"), exist_ok=True)
    if pred is not None:
        with open(os.path.join(set_dir, "pred", name + ".txt"), "w") as f:
            f.write("".join(line + "\n" for line in pred))


def make_small_sequence(rng, mode):
    """Draw one small sequence with its edge cases; returns (length, width, height, gt lines, pred lines|None)."""
    width, height = rng.choice([(640, 480), (1920, 1080), (3760, 480), (1000, 1000)])
    length = rng.choice([1, 2, 3, rng.randint(4, 20), rng.randint(20, 80)])
    n_objects = rng.choice([0, 1, 2, rng.randint(3, 6), rng.randint(3, 6), rng.randint(6, 12),
                           rng.randint(6, 12)])
    decimals = rng.choice([None, 0, 1, 2, 3])
    k = random_knobs(rng)
    crowd = (rng.uniform(0, width), rng.uniform(0, height)) if rng.random() < 0.25 else None
    layout = Layout(rng.uniform(0, 0.5), crowd)
    objects = simulate_objects(rng, length, width, height, n_objects, mode, layout, decimals, False)
    frames = simulate_tracker(rng, objects, length, width, height, k, decimals, mode)
    gt = gt_lines(objects, length, mode, rng, k, decimals)
    pred = pred_lines(frames, decimals, rng)
    r = rng.random()
    if r < 0.05:
        gt = []  # empty gt.txt
    elif r < 0.10:
        pred = []  # empty result file
    elif r < 0.15:
        pred = None  # missing result file
    if rng.random() < 0.5:
        rng.shuffle(gt)
    if pred and rng.random() < 0.5:
        rng.shuffle(pred)
    gt = space_separated(rng, gt)
    pred = space_separated(rng, pred) if pred is not None else None
    return length, width, height, gt, pred


def space_separated(rng, lines):
    """One file in ten uses spaces between fields (TrackEval sniffs the delimiter per file)."""
    return [line.replace(",", " ") for line in lines] if rng.random() < 0.1 else lines


SEQ_NAMES = ["SEQ-{:02d}", "MOT17-{:02d}-SYN", "cam_{:d}", "tud-{:02d}"]


def gen_sets(out, count, seed, mot17_share):
    rng = random.Random(seed)
    for i in range(count):
        set_dir = os.path.join(out, f"set_{i:04d}")
        os.makedirs(set_dir, exist_ok=True)
        mode = "mot17" if rng.random() < mot17_share else "none"
        with open(os.path.join(set_dir, "preproc"), "w") as f:
            f.write(mode + "\n")
        pattern = rng.choice(SEQ_NAMES)
        seqs = [make_small_sequence(rng, mode) for _ in range(rng.choice([1, 1, 2, 3, 4]))]
        if all(seq[-1] is None for seq in seqs):  # a result folder without any file is a usage error
            seqs[0] = seqs[0][:-1] + ([],)
        for s, seq in enumerate(seqs):
            write_sequence(set_dir, pattern.format(s + 1), *seq)


def gen_large(out, sequences, frames, objects, seed, mode):
    """One set with ``sequences`` x ``frames`` and about ``objects`` objects in view per frame."""
    rng = random.Random(seed)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "preproc"), "w") as f:
        f.write(mode + "\n")
    for s in range(sequences):
        k = Knobs(p_miss=0.1, p_burst=0.3, noise=0.08, p_switch=0.005, p_swap=0.5, fp_rate=2.0, ghosts=20,
                  p_dup=0.02, p_part=0.0, p_empty_trk_frame=0.0, p_empty_gt_frame=0.0, p_trail=0.2,
                  p_flat=0.0)
        objs = simulate_objects(rng, frames, 1920, 1080, objects, mode, Layout(0.2), 2, True)
        trk = simulate_tracker(rng, objs, frames, 1920, 1080, k, 2, mode)
        write_sequence(out, f"BENCH-{s + 1:02d}", frames, 1920, 1080,
                       gt_lines(objs, frames, mode, rng, k, 2), pred_lines(trk, 2, rng))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sets", help="many small edge-case sets: OUT/set_NNNN/")
    s.add_argument("--out", required=True)
    s.add_argument("--count", type=int, default=200)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--mot17-share", type=float, default=0.0,
                   help="share of sets with MOT17-style classes/distractors (for --preproc mot17)")
    g = sub.add_parser("large", help="one large set for the benchmark")
    g.add_argument("--out", required=True)
    g.add_argument("--sequences", type=int, default=50)
    g.add_argument("--frames", type=int, default=1000)
    g.add_argument("--objects", type=int, default=30)
    g.add_argument("--seed", type=int, default=7)
    g.add_argument("--preproc", choices=["none", "mot17"], default="none")
    a = ap.parse_args()
    if a.cmd == "sets":
        gen_sets(a.out, a.count, a.seed, a.mot17_share)
    else:
        gen_large(a.out, a.sequences, a.frames, a.objects, a.seed, a.preproc)


if __name__ == "__main__":
    main()
