"""How dark is a parked car's contact shadow at its footprint edge, and how well does the refinement find it?

The pipeline moves each parked car's key point laterally to the edge of its contact shadow in the stitched BEV
(``linemark/fitting/contact.py``): the first pixel outward whose luminance is below ``FittingConfig.contact_ratio``
times the floor's. That ratio belongs to the floors, shadows and cameras, not to the network, so it is measured
on labelled frames. This script does that on sequences with ground truth:

1. **the profile**: for every parked car beside the ego in every ``--every``-th frame, it reads the BEV windows
   the refinement reads, centred on the car's *true* key point (the middle of its footprint edge facing the
   ego). The mean luminance ratio per lateral offset is printed, overall and by lateral distance. The ratio
   at offset 0 is the suggested ``contact_ratio``;
2. **the check**: it starts the refinement from the true key points moved ``--shift`` metres inward and
   outward, and reports how often the refined point lands within 0.15 m of the truth (the boundary line's
   match tolerance), without the angled-row correction of part 3. The key points themselves start at
   ``--shift`` m off, so they are never within it;
3. with ``--perception net`` (or another perception), **the perception's own cars**: its parked cars
   (``parked_cars``, with its key-point noise model) before and after the refinement, each matched to the
   nearest true key point within 1 m, and the share of the refined ones within 0.15 m laterally, before and
   after (what the pipeline gains on these frames); and those in angled rows (``row_lean_deg`` of the
   perception's labels) before, after without the angled-row correction and after with it. Minus their median
   error without it is the suggested ``contact_angled_outward_m``: a calibration of the perception's key points
   on slanted edges (from the true key points the refinement lands only 0.06-0.09 m inward there; the
   network's land 0.2 m inward, as it places them towards the nearer corner). With ``--write-sidecar`` it is
   stored in the model's sidecar (field ``contact``), where the pipeline takes it
   (``linemark.pipeline.resolve_config``). The shipped model's, on the nine tuning layouts (0.197 m, 1 160 cars):

    python -m linemark.eval.contact runs/tune1280/default_970000 runs/tune1280/default_970003 \\
        runs/tune1280/default_970004 runs/tune1280/default_970005 runs/tune1280/night_970200 \\
        runs/tune1280/night_970201 runs/tune1280/occluded_970100 runs/tune1280/occluded_970101 \\
        runs/tune1280/occluded_970102 --every 4 --perception net --write-sidecar

4. with a key-point refiner (``--refiner``, the shipped one by default), **the refiner's own cars**: since session
   36 the pipeline does not move them by a shadow edge (``FittingConfig.contact_refined`` false: their key points
   are better than the edge read from them). Their lateral error overall and in angled rows, where minus the
   median is the suggested ``contact_refined_outward_m`` (the refiner's own inward bias on slanted edges), stored
   by ``--write-sidecar`` in the refiner's sidecar beside the angled-row shift (``contact.refined_outward_m``).

Ground-truth paint labels stand in for the network's (painted pixels are neither floor nor shadow).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from linemark.errors import LineMarkError
from linemark.eval.keypoints import TOL_M
from linemark.fileio import atomic_write_text
from linemark.fitting.config import FittingConfig
from linemark.fitting.contact import contact_windows, refine_by_contact

BANDS_M = ((0.0, 2.5), (2.5, 4.0), (4.0, 12.0))     # lateral distance bands of the profile (|y| of the key point)
MIN_ANGLED_CARS = 50                                  # --write-sidecar needs this many refined cars in angled rows


def measure(seq_dirs: list[str], every: int = 10, shift_m: float = 0.3, cfg: FittingConfig | None = None,
            progress: bool = True, perception=None) -> dict:
    """The profile and the check (module docstring) over the sequences, and with ``perception`` (a
    ``linemark.pipeline`` perception stage) its cars before and after; a JSON-ready dict."""
    from tqdm import tqdm

    from linemark.data.labels import contact_point_m
    from linemark.data.sequence import Sequence
    from linemark.geometry.stitch import Stitcher

    cfg = cfg or FittingConfig()
    if cfg.contact_ratio <= 0:
        cfg = dataclasses.replace(cfg, contact_ratio=FittingConfig().contact_ratio)
    # the check starts from the true key points: the angled-row correction (a calibration of a perception's key
    # points, part 3) is not applied there
    check_cfg = dataclasses.replace(cfg, contact_angled_outward_m=0.0)
    rows: dict[str, list[np.ndarray]] = {"all": [], **{f"{lo:g}-{hi:g} m": [] for lo, hi in BANDS_M}}
    p_cfg = None
    if perception is not None:
        from linemark.pipeline import PipelineConfig, resolve_config

        p_cfg = resolve_config(PipelineConfig(fitting=cfg), perception).fitting     # its key-point calibrations
    p_rows: list[tuple[bool, float, float, float]] = []     # the perception's refined cars (_perception_cars)
    p_held: list[tuple[bool, float]] = []                   # and its key-point refiner's cars
    n_p_cars = 0
    errors: list[float] = []
    n_refined = n_cars = 0
    offsets = None
    for d in seq_dirs:
        seq = Sequence.open(d)
        if not seq.has_ground_truth:
            raise LineMarkError(f"{d}/sequence.json: field 'has_ground_truth' is false: the contact profile needs ground truth")
        spec, half = seq.bev_spec, seq.rig.footprint.width_m / 2
        stitcher = Stitcher(seq.rig, spec)
        if hasattr(perception, "bind_rig"):          # (the key-point refiner picks its boxes on the ground)
            perception.bind_rig(seq.rig)
        for i in tqdm(range(0, len(seq), every), desc=seq.name, unit="frame", disable=not progress, leave=False):
            gt = seq.ground_truth(i)
            if gt.bev_mask is None:
                raise LineMarkError(f"{d}: frame {i}'s ground truth has no BEV mask (field 'bev_mask'): the profile needs it")
            truth = np.array([contact_point_m(v) for v in gt.vehicles_3d if v.parked]).reshape(-1, 2)
            if len(truth) == 0:
                continue
            bev = stitcher.stitch(seq[i].images_list())
            win = contact_windows(truth, bev, gt.bev_mask, spec, half, cfg)
            offsets = win.offsets_m
            ratio = win.ratio()
            for j in range(len(win.index)):
                if not win.inside[j]:
                    continue
                prof = ratio[j]                                              # (R, C)
                rows["all"].append(prof)
                ay = abs(truth[win.index[j], 1])
                for lo, hi in BANDS_M:
                    if lo <= ay < hi:
                        rows[f"{lo:g}-{hi:g} m"].append(prof)
            beside = truth[win.index[win.inside]]
            for sign in (-1.0, 1.0):            # inward, outward
                start = beside.copy()
                start[:, 1] += sign * shift_m * np.sign(beside[:, 1])
                got, _, done = refine_by_contact(start, None, bev, gt.bev_mask, spec, half, check_cfg)
                n_cars += len(start)
                n_refined += int(done.sum())
                errors.extend((np.abs(got[done, 1]) - np.abs(beside[done, 1])).tolist())
            if p_cfg is not None:
                n_p_cars += _perception_cars(perception, seq[i], bev, spec, seq.rig, half, p_cfg, truth, p_rows, p_held)
    if offsets is None or not rows["all"]:
        raise LineMarkError(f"{', '.join(seq_dirs)}: no parked car beside the ego in the frames read (--every {every})")
    profile = {}
    for name, parts in rows.items():
        if not parts:
            continue
        with warnings.catch_warnings():            # (a column painted in every row: no mean, None)
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(np.concatenate(parts, axis=0), axis=0)        # (C,)
        profile[name] = {"n_cars": len(parts), "ratio": [None if not np.isfinite(r) else round(float(r), 4) for r in mean]}
    centre = len(offsets) // 2
    err = np.asarray(errors)
    suggested = profile["all"]["ratio"][centre]
    return {
        "sequences": [str(d) for d in seq_dirs], "every": every, "offsets_m": [round(float(o), 4) for o in offsets],
        "profile": profile, "suggested_contact_ratio": suggested, "contact_ratio_used": cfg.contact_ratio,
        "check": {"shift_m": shift_m, "cars": n_cars, "refined": n_refined,
                  "refined_share": n_refined / n_cars if n_cars else None,
                  "within_tol_share": float(np.mean(np.abs(err) <= TOL_M)) if len(err) else None,
                  "median_error_m": float(np.median(err)) if len(err) else None,
                  "p90_abs_error_m": float(np.percentile(np.abs(err), 90)) if len(err) else None},
        "perception": None if p_cfg is None else _before_after(perception, n_p_cars, p_rows,
                                                               p_cfg.contact_angled_outward_m or 0.0),
        "refiner_cars": None if p_cfg is None else _held_cars(p_held, p_cfg.contact_refined_outward_m or 0.0),
    }


def _perception_cars(perception, frame, bev, spec, rig, half: float, cfg: FittingConfig, truth: np.ndarray,
                     rows: list[tuple[bool, float, float, float]], held: list[tuple[bool, float]] | None = None) -> int:
    """One frame of part 3: appends, per car the step refined matched to a true key point, (in an angled row?,
    signed lateral error (+ outward) before, after without the angled-row correction, after as the step refines
    every car) to ``rows``; and to ``held``, per car with a key point of the key-point refiner matched to a true
    one beside the ego, (in an angled row?, its signed lateral error); returns the number of its cars beside the
    ego matched to a true key point."""
    from linemark.fitting.boundary import parked_cars
    from linemark.fitting.contact import row_lean_deg
    from linemark.fitting.fit import fit_painted, painted_aisle_heading

    masks, boxes, _ = perception(frame, bev, spec)
    cars, var, refined = parked_cars(boxes, rig, cfg, with_refined=True)
    if len(cars) == 0 or len(truth) == 0 or cfg.keypoint_std_m is None:
        return 0
    # (as the pipeline: the rows' lean against the aisle angle of the frame's painted lines; no prior here)
    aisle = painted_aisle_heading(fit_painted(masks.labels, cfg, spec.m_per_px))
    got, _, done = refine_by_contact(cars, var, bev, masks.labels, spec, half, cfg, aisle)
    plain, _, _ = refine_by_contact(cars, var, bev, masks.labels, spec, half,
                                    dataclasses.replace(cfg, contact_angled_outward_m=0.0), aisle)
    lean = row_lean_deg(masks.labels, spec, half, aisle_heading_rad=aisle)
    d = np.linalg.norm(cars[:, None, :] - truth[None, :, :], axis=2)           # (K, T)
    j = d.argmin(axis=1)
    matched = (d[np.arange(len(cars)), j] <= 1.0) & (np.abs(cars[:, 1]) > half)
    side = np.sign(truth[j, 1])
    for k in np.flatnonzero(matched & done).tolist():
        s, t = float(side[k]), truth[j[k], 1]
        angled = bool(lean[1.0 if cars[k, 1] > 0 else -1.0] > cfg.contact_angled_lean_deg)
        rows.append((angled, s * (cars[k, 1] - t), s * (plain[k, 1] - t), s * (got[k, 1] - t)))
    if held is not None:            # the refiner's cars, which the pipeline does not move by an edge (step 7)
        for k in np.flatnonzero(matched & refined).tolist():
            s, t = float(side[k]), truth[j[k], 1]
            held.append((bool(lean[1.0 if cars[k, 1] > 0 else -1.0] > cfg.contact_angled_lean_deg), s * (cars[k, 1] - t)))
    return int(matched.sum())


def _held_cars(held: list[tuple[bool, float]], shift_in_use: float = 0.0) -> dict:
    """Part 3's numbers for the key-point refiner's cars (not moved by an edge in the pipeline): all of them, and
    those in angled rows before and after the outward shift ``shift_in_use`` m (``contact_refined_outward_m``;
    its suggested value is minus their median error)."""
    out: dict = {"cars": len(held), "angled": {"cars": int(sum(a for a, _ in held))}}
    if not held:
        return out
    a = np.asarray(held, float)
    ang, e = a[:, 0] > 0, a[:, 1]
    out.update({"within_tol_share": float(np.mean(np.abs(e) <= TOL_M)), "median_error_m": float(np.median(e))})
    if ang.any():
        after = np.where(ang, e + shift_in_use, e)
        out["within_tol_share_after"] = float(np.mean(np.abs(after) <= TOL_M))
        out["angled"].update({
            "within_tol_share": float(np.mean(np.abs(e[ang]) <= TOL_M)),
            "within_tol_share_after": float(np.mean(np.abs(e[ang] + shift_in_use) <= TOL_M)),
            "median_error_m": float(np.median(e[ang])), "suggested_contact_refined_outward_m": float(max(-np.median(e[ang]), 0.0)),
            "shift_in_use_m": shift_in_use})
    return out


def _before_after(perception, n_cars: int, rows: list[tuple[bool, float, float, float]], shift_in_use: float = 0.0) -> dict:
    """Part 3's numbers: all refined cars (before / after as the pipeline refines, with the angled-row shift
    ``shift_in_use`` m), and those in angled rows (also after without the correction; its suggested value is
    minus their median error without it)."""
    out = {"name": getattr(perception, "name", type(perception).__name__), "cars": n_cars, "refined": len(rows)}
    if not rows:
        return out
    a = np.asarray(rows, float)
    ang, b, plain, after = a[:, 0] > 0, a[:, 1], a[:, 2], a[:, 3]
    out.update({"within_tol_share_before": float(np.mean(np.abs(b) <= TOL_M)),
                "within_tol_share_after": float(np.mean(np.abs(after) <= TOL_M)),
                "median_error_m_before": float(np.median(b)), "median_error_m_after": float(np.median(after)),
                "rms_m_before": float(np.sqrt(np.mean(b ** 2))), "rms_m_after": float(np.sqrt(np.mean(after ** 2))),
                "angled": {"refined": int(ang.sum())}})
    if ang.any():
        out["angled"].update({
            "within_tol_share_before": float(np.mean(np.abs(b[ang]) <= TOL_M)),
            "within_tol_share_uncorrected": float(np.mean(np.abs(plain[ang]) <= TOL_M)),
            "within_tol_share_after": float(np.mean(np.abs(after[ang]) <= TOL_M)),
            "median_error_m_uncorrected": float(np.median(plain[ang])),
            "suggested_contact_angled_outward_m": float(-np.median(plain[ang])), "shift_in_use_m": shift_in_use})
    return out


def report(r: dict) -> str:
    offs = r["offsets_m"]
    idx = list(range(0, len(offs), 3))
    lines = ["Luminance over the floor's across the true footprint edge (offset m, + outward, into the car):",
             "  offset      " + " ".join(f"{offs[k]:+5.2f}" for k in idx)]
    for name, p in r["profile"].items():
        vals = " ".join("   - " if p["ratio"][k] is None else f"{p['ratio'][k]:5.2f}" for k in idx)
        lines.append(f"  {name:10s}  {vals}   ({p['n_cars']} cars)")
    c = r["check"]
    lines.append(f"Suggested contact_ratio (the ratio at offset 0): {r['suggested_contact_ratio']:.3f} "
                 f"(in use: {r['contact_ratio_used']:.3f})")
    if c["within_tol_share"] is not None:
        lines.append(f"Check at {r['contact_ratio_used']:.2f}, from the true key points {c['shift_m']:.2f} m in or out: "
                     f"{c['refined']} of {c['cars']} refined ({100 * c['refined_share']:.0f} %); of those "
                     f"{100 * c['within_tol_share']:.1f} % within {TOL_M} m, median error {c['median_error_m']:+.3f} m "
                     f"(+ outward), p90 |error| {c['p90_abs_error_m']:.3f} m")
    p = r.get("perception")
    if p is not None:
        if p["refined"]:
            lines.append(f"Perception '{p['name']}': {p['refined']} of its {p['cars']} cars beside the ego refined; of those, "
                         f"within {TOL_M} m laterally {100 * p['within_tol_share_before']:.1f} % -> "
                         f"{100 * p['within_tol_share_after']:.1f} %, median error {p['median_error_m_before']:+.3f} -> "
                         f"{p['median_error_m_after']:+.3f} m, rms {p['rms_m_before']:.3f} -> {p['rms_m_after']:.3f} m")
            g = p["angled"]
            if g["refined"]:
                lines.append(f"  in angled rows ({g['refined']} cars): within {TOL_M} m {100 * g['within_tol_share_before']:.1f} % -> "
                             f"{100 * g['within_tol_share_uncorrected']:.1f} % uncorrected (median error "
                             f"{g['median_error_m_uncorrected']:+.3f} m) -> {100 * g['within_tol_share_after']:.1f} % with "
                             f"the shift in use ({g['shift_in_use_m']:.3f} m); suggested contact_angled_outward_m: "
                             f"{g['suggested_contact_angled_outward_m']:.3f}")
        else:
            lines.append(f"Perception '{p['name']}': none of its {p['cars']} cars was refined (no key-point noise model, "
                         "or no edge found)")
    h = r.get("refiner_cars")
    if h is not None and h["cars"]:
        lines.append(f"Its key-point refiner's cars beside the ego (the pipeline does not move them by an edge: "
                     f"contact_refined false): {h['cars']}, within {TOL_M} m {100 * h['within_tol_share']:.1f} %, median error "
                     f"{h['median_error_m']:+.3f} m")
        g = h["angled"]
        if g["cars"]:
            lines.append(f"  in angled rows ({g['cars']} cars): within {TOL_M} m {100 * g['within_tol_share']:.1f} % "
                         f"(median error {g['median_error_m']:+.3f} m) -> {100 * g['within_tol_share_after']:.1f} % with "
                         f"the shift in use ({g['shift_in_use_m']:.3f} m); all of them -> "
                         f"{100 * h['within_tol_share_after']:.1f} %; suggested contact_refined_outward_m: "
                         f"{g['suggested_contact_refined_outward_m']:.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.eval.contact", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", help="sequence folders with ground truth")
    ap.add_argument("--every", type=int, default=10, help="read every N-th frame (default 10)")
    ap.add_argument("--shift", type=float, default=0.3, help="the check's start, metres off the true key point (default 0.3)")
    ap.add_argument("--ratio", type=float, default=None, help="the check's contact_ratio (default: FittingConfig's)")
    ap.add_argument("--perception", default=None, choices=("net", "gt-noisy"),
                    help="also run this perception and compare its cars before and after the refinement")
    ap.add_argument("--model", default=None, help="the network for --perception net (default: the shipped one; "
                                                  "--write-sidecar writes its sidecar)")
    ap.add_argument("--refiner", default="auto", metavar="auto|none|PATH",
                    help="with --perception net: the key-point refiner after the network (as linemark eval --refiner)")
    ap.add_argument("--json", default=None, help="write the numbers here")
    ap.add_argument("--write-sidecar", action="store_true",
                    help="store the suggested contact_angled_outward_m in the model's sidecar (field 'contact'; needs "
                         f"--perception net and at least {MIN_ANGLED_CARS} refined cars in angled rows), where the "
                         "pipeline takes it; with a refiner in the refiner's sidecar")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.every < 1:
            raise LineMarkError(f"--every: must be >= 1, got {a.every}")
        if a.write_sidecar and a.perception != "net":
            raise LineMarkError(f"--write-sidecar: field 'perception' is {a.perception!r}; the angled-row shift calibrates "
                                "a network's key points, so the flag needs --perception net")
        if a.model is not None and a.perception != "net":
            raise LineMarkError(f"--model: field 'perception' is {a.perception!r}; a model is the network's, so the flag "
                                "needs --perception net")
        cfg = FittingConfig() if a.ratio is None else FittingConfig(contact_ratio=a.ratio)
        perception = None
        if a.perception is not None:
            from linemark.pipeline import make_perception

            perception = make_perception(a.perception, model=a.model, refiner=a.refiner)
        r = measure(a.sequences, a.every, a.shift, cfg, progress=not a.no_progress, perception=perception)
    except LineMarkError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(report(r))
    if a.json:
        atomic_write_text(Path(a.json), json.dumps(r, indent=1))
        print(f"wrote {a.json}")
    if a.write_sidecar:
        try:
            p = write_angled_shift(perception.runtime.path, r, a.every, a.model, getattr(perception, "refiner", None))
        except LineMarkError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"the contact calibration (contact_angled_outward_m, and a refiner's contact_refined_outward_m) written to {p}")
    return 0


def write_angled_shift(onnx_path, r: dict, every: int, model: str | None = None, refiner=None) -> Path:
    """Store the measured angled-row shift of :func:`measure`'s result ``r`` (its perception part) in the
    sidecar of ``onnx_path`` (field ``contact``), or with ``refiner`` (a KeypointRefiner after that network) in the
    refiner's, with the refiner's own cars' shift (``refined_outward_m``) when at least :data:`MIN_ANGLED_CARS` of
    them were in angled rows; :class:`LineMarkError` and the sidecar unchanged when fewer than :data:`MIN_ANGLED_CARS` refined
    cars in angled rows were measured."""
    from linemark.net.keypoint_refiner import write_calibration

    g = ((r.get("perception") or {}).get("angled") or {})
    n = int(g.get("refined", 0))
    if n < MIN_ANGLED_CARS or g.get("suggested_contact_angled_outward_m") is None:
        raise LineMarkError(f"--write-sidecar: {n} refined cars in angled rows, fewer than {MIN_ANGLED_CARS}; the "
                            "sidecar is unchanged")
    shift = float(g["suggested_contact_angled_outward_m"])
    if not 0.0 <= shift < 1.0:
        raise LineMarkError(f"--write-sidecar: the suggested contact_angled_outward_m is {shift:.3f} m, outside [0, 1); "
                            "the sidecar is unchanged")
    section = {"angled_outward_m": round(shift, 4), "measured_on": r["sequences"], "angled_cars": n,
               "median_error_m_uncorrected": round(float(g["median_error_m_uncorrected"]), 4),
               "command": "python -m linemark.eval.contact " + " ".join(r["sequences"])
                          + f" --every {every} --perception net" + (f" --model {model}" if model else "")
                          + (f" --refiner {refiner.path}" if refiner is not None else "") + " --write-sidecar"}
    h = ((r.get("refiner_cars") or {}).get("angled") or {})
    if refiner is not None and int(h.get("cars", 0)) >= MIN_ANGLED_CARS and h.get("suggested_contact_refined_outward_m") is not None:
        # the refiner's own cars in angled rows (FittingConfig.contact_refined_outward_m), measured in the same run
        section.update({"refined_outward_m": round(float(h["suggested_contact_refined_outward_m"]), 4),
                        "refined_angled_cars": int(h["cars"]),
                        "refined_median_error_m": round(float(h["median_error_m"]), 4)})
    return write_calibration(onnx_path, refiner, "contact", section)


if __name__ == "__main__":
    sys.exit(main())
