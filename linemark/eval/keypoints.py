"""How precise are a perception's vehicle key points on the ground, camera by camera?

The stationary-vehicle boundary line runs through the parked cars' ground key points (the middle of the
footprint edge facing the ego: ``VehicleBoxes.contact_uv`` placed on the ground with the fisheye IPM,
``linemark/fitting/boundary.py``). This script runs a perception over sequences with ground truth, pairs
each of its confident parked boxes with the ground-truth box of the same camera it overlaps most (IoU >=
``--min-iou``, each ground-truth box once, best pairs first), and compares the two key points on the ground:
the **lateral error** (the one that places the line; + away from the ego) and the longitudinal one, per
camera. Its suggested ``FittingConfig.keypoint_std_m`` is each camera's root-mean-square lateral error over
the key points within ``--max-lateral`` m to the side (where the boundary rule looks), the front and rear
cameras pooled and the two side cameras pooled (the rig is symmetric; a layout is not). It is the rms over
every distance, not divided by the growth with distance that ``keypoint_std_m`` is applied with, so it overstates
the noise at the reference distance (the shipped model's, divided by that growth: 0.23 m front / rear, 0.14 m
side): the side cameras' value (0.30 m) is the backend's tuned ``car_meas_std_m``, so the weights keep the car
filter's operating point for them and take the measured front / side ratio for the others. With
``--write-sidecar`` it is stored in the model's sidecar (field ``keypoints``), where the pipeline takes it
(``Perception.keypoint_std_m``): the shipped model's was measured on the three tuning layouts,

    python -m linemark.eval.keypoints runs/tune1280/default_970000 runs/tune1280/default_970003 \\
        runs/tune1280/occluded_970100 --write-sidecar
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linemark.errors import LineMarkError
from linemark.eval.matching import MatchRule
from linemark.fileio import atomic_write_text
from linemark.geometry.rig import CAMERA_ORDER, Rig
from linemark.net.metrics import greedy_pairs
from linemark.structures import VehicleBoxes

PAIRS = (("front", "rear"), ("left", "right"))    # cameras pooled for the suggested stds
TOL_M = MatchRule().max_mean_dist_m                # a boundary line this far off is still correct (docs/metrics.md)


@dataclass(frozen=True)
class KeypointErrors:
    """Paired key points on the ground, all fields of length N: ``camera`` (N,) index into CAMERA_ORDER;
    ``gt_m`` (N, 2) the true key point (ego x, y m); ``lateral_m`` (N,) error across the ego heading,
    + away from the ego; ``longitudinal_m`` (N,) error along it (+ forward); ``car_id`` (N,) int64 the true
    car's identity (its ground-truth track id, unique over the collection; -1 unknown); ``spread_x_m`` (N,) the
    detected key point's refiner spread times the ground's lateral metres per camera pixel there (m: what
    ``FittingConfig.keypoint_spread_std`` is read at; NaN without a spread)."""

    camera: np.ndarray
    gt_m: np.ndarray
    lateral_m: np.ndarray
    longitudinal_m: np.ndarray
    car_id: np.ndarray = None  # type: ignore[assignment]
    spread_x_m: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.lateral_m)
        cid = np.full(n, -1, np.int64) if self.car_id is None else np.asarray(self.car_id, np.int64).reshape(n)
        object.__setattr__(self, "car_id", cid)
        sx = np.full(n, np.nan) if self.spread_x_m is None else np.asarray(self.spread_x_m, np.float64).reshape(n)
        object.__setattr__(self, "spread_x_m", sx)

    @classmethod
    def concat(cls, parts: list[KeypointErrors]) -> KeypointErrors:
        if not parts:
            return cls(np.zeros(0, np.int8), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
        return cls(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("camera", "gt_m", "lateral_m", "longitudinal_m", "car_id", "spread_x_m")))


def pair_keypoints(det: VehicleBoxes, gt: VehicleBoxes, rig: Rig, min_score: float = 0.5,
                   min_iou: float = 0.5) -> KeypointErrors:
    """One frame: the detected parked boxes (score >= ``min_score``, with a key point) paired with the
    ground-truth parked boxes of their camera (:func:`~linemark.net.metrics.greedy_pairs`, the network
    evaluation's pairing: by decreasing score, IoU >= ``min_iou``), their key points on the ground compared
    (pairs whose key point misses the ground in either are left out)."""
    from linemark.fitting.boundary import keypoints_to_ground, lateral_m_per_px

    det_ok = (det.scores >= min_score) & det.parked & np.all(np.isfinite(det.contact_uv), axis=1)
    gt_ok = gt.parked & np.all(np.isfinite(gt.contact_uv), axis=1)
    pairs = greedy_pairs(det.boxes_xyxy.astype(np.float64), det.scores, det.camera, gt.boxes_xyxy.astype(np.float64),
                         gt.camera, min_iou, det_ok, gt_ok)
    if not pairs:
        return KeypointErrors.concat([])
    ia, ib = np.array([(d, g) for d, g, _ in pairs]).T
    cams = det.camera[ia].astype(np.int64)
    pd = keypoints_to_ground(rig, det.contact_uv[ia].astype(np.float64), cams)
    pg = keypoints_to_ground(rig, gt.contact_uv[ib].astype(np.float64), cams)
    ok = np.all(np.isfinite(pd), axis=1) & np.all(np.isfinite(pg), axis=1)
    pd, pg = pd[ok], pg[ok]
    side = np.where(pg[:, 1] >= 0, 1.0, -1.0)
    spread = det.contact_spread_px[ia][ok].astype(np.float64)
    if np.isfinite(spread).any():
        spread = spread * lateral_m_per_px(rig, det.contact_uv[ia][ok].astype(np.float64), cams[ok])
    return KeypointErrors(cams[ok].astype(np.int8), pg, side * (pd[:, 1] - pg[:, 1]), pd[:, 0] - pg[:, 0],
                          gt.track_id[ib][ok].astype(np.int64), spread)


MIN_GROUP = 10       # a (car, camera) pair needs this many key points for the bias share
MIN_GROUPS = 5       # ... and the share this many such pairs


def bias_share(err: KeypointErrors, sel: np.ndarray) -> tuple[float | None, int]:
    """(The share of the mean square lateral error that is a bias of the (car, camera) pair, the number of pairs)
    over the key points ``sel`` (N,) bool: the pairs with at least :data:`MIN_GROUP` key points of a known car,
    ``sum_g n_g mean_g^2 / sum e^2`` (as ``linemark.eval.headroom``'s ``bias_share`` of tracks). It is what no
    averaging over the frames removes: ``BackendConfig.car_bias_share``. The pair means also hold a little of the
    frame-to-frame noise (correlated over about 5 frames), so it is an upper estimate. None with fewer than
    :data:`MIN_GROUPS` pairs."""
    ok = sel & (err.car_id >= 0)
    key = err.car_id[ok] * len(CAMERA_ORDER) + err.camera[ok].astype(np.int64)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    big = cnt[inv] >= MIN_GROUP
    n_groups = int(np.count_nonzero(cnt >= MIN_GROUP))
    e = err.lateral_m[ok][big]
    if n_groups < MIN_GROUPS or not np.any(e != 0):
        return None, n_groups
    g = inv[big]
    mean = np.bincount(g, weights=e, minlength=len(cnt)) / np.maximum(np.bincount(g, minlength=len(cnt)), 1)
    return float(np.sum(mean[g] ** 2) / np.sum(e * e)), n_groups


SPREAD_BINS = 8      # the spread table: this many bins of equal counts of the spread ...
SPREAD_MIN_BIN = 50  # ... of at least this many key points each


def spread_table(err: KeypointErrors, sel: np.ndarray) -> dict | None:
    """The key points' ground noise against their spread (``FittingConfig.keypoint_spread_std``) over the key
    points ``sel`` (N,) bool that carry a spread: :data:`SPREAD_BINS` bins of equal counts of ``spread_x_m``,
    each bin's median ``x_m`` and its root-mean-square lateral error ``std_m`` (the rms, as the per-camera noise:
    the few gross errors are what the weights must see), made non-decreasing along x (running maximum); with
    ``n`` per bin. None with fewer than :data:`SPREAD_MIN_BIN` key points a bin."""
    ok = sel & np.isfinite(err.spread_x_m)
    n = int(np.count_nonzero(ok))
    if n < SPREAD_BINS * SPREAD_MIN_BIN:
        return None
    x, e = err.spread_x_m[ok], err.lateral_m[ok]
    order = np.argsort(x, kind="stable")
    bins = np.array_split(order, SPREAD_BINS)
    xs = [float(np.median(x[b])) for b in bins]
    sd = np.maximum.accumulate([float(np.sqrt(np.mean(e[b] ** 2))) for b in bins])
    if any(b <= a for a, b in zip(xs, xs[1:], strict=False)):
        return None                                     # (ties: a spread that does not vary)
    return {"x_m": [round(v, 5) for v in xs], "std_m": [round(float(v), 4) for v in sd],
            "n": [int(len(b)) for b in bins]}


def _near(err: KeypointErrors, max_lateral_m: float, min_lateral_m: float, max_along_m: float) -> np.ndarray:
    """(N,) bool: the key points ``min_lateral_m < |y| <= max_lateral_m`` and ``|x| <= max_along_m`` (ego m)."""
    y = np.abs(err.gt_m[:, 1])
    return (y > min_lateral_m) & (y <= max_lateral_m) & (np.abs(err.gt_m[:, 0]) <= max_along_m)


def summarize(err: KeypointErrors, max_lateral_m: float, min_lateral_m: float,
              max_along_m: float = float("inf")) -> dict:
    """Per camera and per pooled pair (:data:`PAIRS`): n, median, robust std (1.4826 MAD) and rms of the
    lateral error, the median and 90th percentile of its magnitude, the share within :data:`TOL_M` (the line's
    tolerance), median longitudinal error and :func:`bias_share`, over key points with
    ``min_lateral_m < |y| <= max_lateral_m`` and ``|x| <= max_along_m``; ``keypoint_std_m``: the pooled rms in CAMERA_ORDER (None where a
    pair has fewer than 20 key points); ``bias_share``: over all four cameras (None: too few cars followed)."""
    near = _near(err, max_lateral_m, min_lateral_m, max_along_m)

    def stats(sel: np.ndarray) -> dict:
        lat, lon = err.lateral_m[sel], err.longitudinal_m[sel]
        if len(lat) == 0:
            return {"n": 0}
        med = float(np.median(lat))
        share, groups = bias_share(err, sel)
        return {"n": int(len(lat)), "lateral_median_m": round(med, 4),
                "lateral_abs_median_m": round(float(np.median(np.abs(lat))), 4),
                "lateral_abs_p90_m": round(float(np.percentile(np.abs(lat), 90)), 4),
                "within_tol_share": round(float(np.mean(np.abs(lat) <= TOL_M)), 4),
                "lateral_robust_std_m": round(float(1.4826 * np.median(np.abs(lat - med))), 4),
                "lateral_rms_m": round(float(np.sqrt(np.mean(lat * lat))), 4),
                "longitudinal_median_m": round(float(np.median(lon)), 4),
                "bias_share": None if share is None else round(share, 4), "bias_groups": groups}

    out = {"cameras": {name: stats(near & (err.camera == k)) for k, name in enumerate(CAMERA_ORDER)}, "pooled": {}}
    std: dict[str, float | None] = {}
    for pair in PAIRS:
        sel = near & np.isin(err.camera, [CAMERA_ORDER.index(c) for c in pair])
        s = out["pooled"]["+".join(pair)] = stats(sel)
        for c in pair:
            std[c] = s["lateral_rms_m"] if s["n"] >= 20 else None
    out["keypoint_std_m"] = [std[c] for c in CAMERA_ORDER]
    share, groups = bias_share(err, near)
    out["bias_share"] = None if share is None else round(share, 4)
    out["bias_groups"] = groups
    out["spread_std"] = spread_table(err, near)
    return out


def format_summary(s: dict) -> str:
    def pct(v) -> str:
        return "     -" if v is None else f"{100 * v:5.1f}%"

    lines = ["lateral error of the ground key points (+ away from the ego), m; bias: the share of its mean square "
             "that is a bias of the (car, camera) pair",
             f"  {'camera':12s} {'n':>6s} {'median':>8s} {'rob.std':>8s} {'rms':>8s} {'|e| p50':>8s} {'|e| p90':>8s} "
             f"{'<=' + format(TOL_M, '.2f') + ' m':>8s} {'bias':>7s}   longitudinal median"]
    for name, d in list(s["cameras"].items()) + list(s["pooled"].items()):
        if d["n"] == 0:
            lines.append(f"  {name:12s} {0:6d}")
            continue
        lines.append(f"  {name:12s} {d['n']:6d} {d['lateral_median_m']:+8.3f} {d['lateral_robust_std_m']:8.3f} "
                     f"{d['lateral_rms_m']:8.3f} {d['lateral_abs_median_m']:8.3f} {d['lateral_abs_p90_m']:8.3f} "
                     f"{pct(d['within_tol_share']):>8s} {pct(d.get('bias_share')):>7s}   {d['longitudinal_median_m']:+.3f}")
    lines.append("suggested FittingConfig.keypoint_std_m (front, rear, left, right): "
                 + ", ".join("-" if v is None else f"{v:.2f}" for v in s["keypoint_std_m"]))
    b = s.get("bias_share")
    lines.append("suggested BackendConfig.car_bias_share (all cameras): "
                 + (f"{b:.3f} ({s['bias_groups']} (car, camera) pairs of >= {MIN_GROUP} key points)" if b is not None
                    else f"- (fewer than {MIN_GROUPS} (car, camera) pairs of >= {MIN_GROUP} key points)"))
    t = s.get("spread_std")
    if t is not None:
        lines.append("suggested FittingConfig.keypoint_spread_std (key points with a refiner's spread; x = spread x "
                     "lateral m per px -> rms lateral error):")
        lines.append("  " + "  ".join(f"{x:.3f}->{sd:.3f}" for x, sd in zip(t["x_m"], t["std_m"], strict=True)))
    return "\n".join(lines)


def plot_errors(path: str | Path, err: KeypointErrors, max_lateral_m: float, min_lateral_m: float, title: str = "",
                max_along_m: float = float("inf")) -> None:
    """Write a PNG: per camera, the histogram of the lateral error (top) and the lateral error against the
    true key point's position along the ego (middle), over the key points :func:`summarize` counts; with a
    refiner's spreads a third row: the error's magnitude against the spread x metres per pixel, with the rms of
    the pooled :func:`spread_table` (the noise the fitting gives them) and that camera's own rms per bin."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from linemark.fileio import atomic_write_bytes

    near = _near(err, max_lateral_m, min_lateral_m, max_along_m)
    table = spread_table(err, near)
    rows = 3 if table is not None else 2
    fig, axes = plt.subplots(rows, len(CAMERA_ORDER), figsize=(14, 3 * rows), sharey="row")
    bins = np.linspace(-1.5, 1.5, 61)
    for k, name in enumerate(CAMERA_ORDER):
        sel = near & (err.camera == k)
        lat = err.lateral_m[sel]
        top, bottom = axes[0, k], axes[1, k]
        top.hist(np.clip(lat, bins[0], bins[-1]), bins=bins, color="tab:blue")
        rms = float(np.sqrt(np.mean(lat * lat))) if len(lat) else float("nan")
        med = float(np.median(lat)) if len(lat) else float("nan")
        top.set_title(f"{name}: n {len(lat)}, median {med:+.2f} m, rms {rms:.2f} m", fontsize=9)
        top.axvline(0.0, color="k", lw=0.8)
        for t in (-0.15, 0.15):
            top.axvline(t, color="tab:red", lw=0.8, ls="--")
        top.set_xlabel("lateral error (m, + away from the ego)")
        bottom.scatter(err.gt_m[sel, 0], np.clip(lat, bins[0], bins[-1]), s=2, alpha=0.3)
        bottom.axhline(0.0, color="k", lw=0.8)
        bottom.set_xlabel("true key point x (m, ego forward)")
        bottom.grid(alpha=0.3)
        if table is not None:
            ax = axes[2, k]
            sx = err.spread_x_m[sel]
            ok = np.isfinite(sx)
            ax.scatter(sx[ok], np.maximum(np.abs(lat[ok]), 1e-3), s=2, alpha=0.2)
            ax.plot(table["x_m"], table["std_m"], "o-", color="tab:red", lw=1.2, ms=3, label="table (all cameras)")
            if ok.sum() >= SPREAD_BINS * 10:
                b = np.array_split(np.argsort(sx[ok]), SPREAD_BINS)
                ax.plot([np.median(sx[ok][i]) for i in b], [np.sqrt(np.mean(lat[ok][i] ** 2)) for i in b], "s--",
                        color="tab:green", lw=1, ms=3, label="this camera's rms")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.axhline(TOL_M, color="tab:red", lw=0.8, ls="--")
            ax.set_xlabel("refiner spread x lateral m per px (m)")
            ax.grid(alpha=0.3, which="both")
            if k == 0:
                ax.set_ylabel("|lateral error| (m)")
                ax.legend(fontsize=7, loc="upper left")
    axes[0, 0].set_ylabel("key points")
    axes[1, 0].set_ylabel("lateral error (m)")
    if title:
        fig.suptitle(title + "  (dashed: the 0.15 m a boundary line may be off)", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.eval.keypoints", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", type=Path, nargs="+", metavar="SEQ", help="sequence folder(s) with ground truth")
    ap.add_argument("--model", default=None, help="the network (default: the shipped one)")
    ap.add_argument("--perception", default="net", choices=("net", "gt", "gt-noisy"))
    ap.add_argument("--min-score", type=float, default=0.5, help="boxes below this score are left out (the fitting's default)")
    ap.add_argument("--min-iou", type=float, default=0.5, help="a detected box pairs with a true one from this IoU")
    ap.add_argument("--max-lateral", type=float, default=6.0, help="key points farther to the side (m) are not summarised")
    ap.add_argument("--min-lateral", type=float, default=1.0, help="... nor those closer (beside the ego, m)")
    ap.add_argument("--max-along", type=float, default=float("inf"),
                    help="... nor those farther ahead or behind (m; default: every one, as the calibrations were "
                         "measured; the boundary rule reads the BEV's range, about 8 m)")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the summary as JSON")
    ap.add_argument("--plot", type=Path, default=None, metavar="FILE.png",
                    help="write the lateral errors per camera (histogram, and against the position along the ego)")
    ap.add_argument("--refiner", default="auto", metavar="auto|none|PATH",
                    help="with --perception net: the key-point refiner after the network (as linemark eval --refiner)")
    ap.add_argument("--perception-cache", type=Path, default=None, metavar="DIR",
                    help="with --perception net: the network's outputs per frame, read back where an earlier run left "
                         "them (as linemark eval --perception-cache)")
    ap.add_argument("--write-sidecar", action="store_true",
                    help="store the suggested keypoint_std_m in the model's sidecar (needs --perception net), where the "
                         "pipeline takes it; with a refiner in the refiner's sidecar (measured with this network)")
    ap.add_argument("--every", type=int, default=1, help="read every N-th frame (default 1: all)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.every < 1:
            raise LineMarkError(f"--every: must be >= 1, got {a.every}")
        if a.write_sidecar and a.perception != "net":
            raise LineMarkError(f"--write-sidecar: field 'perception' is {a.perception!r}; the key-point noise is a "
                                "network's, so the flag needs --perception net")
        runtime = None
        if a.perception == "net":
            from linemark.net.runtime import LineMarkRuntime
            runtime = LineMarkRuntime.load(a.model)
        perc = None
        if a.perception == "net":
            from linemark.pipeline import NetPerception
            perc = NetPerception(runtime, refiner=a.refiner)
        err = collect(a.sequences, a.perception, runtime, a.min_score, a.min_iou, progress=not a.no_progress,
                      perception_cache=a.perception_cache, net=perc, every=a.every)
        s = summarize(err, a.max_lateral, a.min_lateral, a.max_along)
        s["sequences"] = [str(p) for p in a.sequences]
        print(format_summary(s))
        if a.json:
            atomic_write_text(a.json, json.dumps(s, indent=1))
        if a.plot:
            plot_errors(a.plot, err, a.max_lateral, a.min_lateral,
                        title=f"{a.perception} key points on {len(a.sequences)} sequence(s)", max_along_m=a.max_along)
        if a.write_sidecar:
            if None in s["keypoint_std_m"]:
                raise LineMarkError("--write-sidecar: fewer than 20 key points of a camera pair; the sidecar is unchanged")
            if s["bias_share"] is None:
                raise LineMarkError(f"--write-sidecar: fewer than {MIN_GROUPS} cars followed by a camera over "
                                    f"{MIN_GROUP} frames (field 'bias_share'); the sidecar is unchanged")
            from linemark.net.keypoint_refiner import write_calibration

            section = {"keypoint_std_m": s["keypoint_std_m"], "bias_share": s["bias_share"],
                       **({"spread_std": s["spread_std"]} if s.get("spread_std") is not None else {}),
                       "measured_on": s["sequences"], "pooled": s["pooled"],
                       "command": "python -m linemark.eval.keypoints " + " ".join(s["sequences"])
                                  + (f" --model {a.model}" if a.model else "")
                                  + (f" --refiner {a.refiner}" if a.refiner != "auto" else "")
                                  + (f" --every {a.every}" if a.every != 1 else "")
                                  + (f" --max-along {a.max_along:g}" if np.isfinite(a.max_along) else "")
                                  + " --write-sidecar"}
            p = write_calibration(runtime.path, perc.refiner, "keypoints", section)
            print(f"keypoint_std_m and bias_share written to {p}")
    except LineMarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def collect(sequences: list[Path], perception: str = "net", runtime=None, min_score: float = 0.5,
            min_iou: float = 0.5, progress: bool = True, perception_cache: Path | None = None,
            net=None, every: int = 1) -> KeypointErrors:
    """:func:`pair_keypoints` over every frame of ``sequences`` (each needs ground truth); ``runtime``: the
    network for ``perception`` "net" (default: the shipped one); ``net``: that perception already made (a
    :class:`~linemark.pipeline.NetPerception`, e.g. with a refiner); ``perception_cache``: the network's outputs
    per frame kept there (:mod:`linemark.net.frame_cache`); ``every``: every N-th frame only."""
    from tqdm import tqdm

    from linemark.data.sequence import Sequence
    from linemark.pipeline import NetPerception, Pipeline, PipelineConfig, make_perception

    base = net if net is not None else (NetPerception(runtime) if perception == "net" and runtime is not None
                                        else make_perception(perception))
    parts = []
    for k, path in enumerate(sequences):
        seq = Sequence.open(path)
        if not seq.has_ground_truth:
            raise LineMarkError(f"{seq.root}: no ground truth (sequence.json field 'has_ground_truth' is false)")
        perc = base
        if perception_cache is not None and perception == "net":
            from linemark.net.frame_cache import CachedNetPerception
            perc = CachedNetPerception(base, perception_cache, seq)
        # (the pipeline gives the perception the rig: the refiner picks its boxes by their ground position)
        stitcher = Pipeline(seq.rig, seq.bev_spec, PipelineConfig(), perc).stitcher if perc.needs_images else None
        for i in tqdm(range(0, len(seq), every), desc=f"key points {seq.name}", unit="frame", disable=not progress, leave=False):
            f = seq[i]
            bev = stitcher.stitch(f.images_list()) if stitcher is not None else None
            _, boxes, _ = perc(f, bev, seq.bev_spec)
            e = pair_keypoints(boxes, f.gt.vehicles_2d, seq.rig, min_score, min_iou)
            # (track ids are a sequence's own: the sequence's index makes them unique over the collection)
            parts.append(dataclasses.replace(e, car_id=np.where(e.car_id >= 0, e.car_id + (k << 32), -1)))
    return KeypointErrors.concat(parts)


if __name__ == "__main__":
    sys.exit(main())
