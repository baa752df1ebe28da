"""``linemark rig``: import a real-world calibration folder into ``rig.json``, or summarise a rig.

    linemark rig import SRC --out rig.json [--layout NAME]
    linemark rig show rig.json
"""

from __future__ import annotations

import argparse

import numpy as np

from linemark.geometry.importers import LAYOUTS, import_rig, native_bev
from linemark.geometry.rig import Rig
from linemark.geometry.transforms import T_to_se2


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "rig", help="import a calibration folder into rig.json, or show a rig",
        description="Import one of the known calibration layouts into LineMark's rig.json, or show a rig.",
    )
    sub = p.add_subparsers(dest="rig_command", metavar="ACTION", required=True)
    imp = sub.add_parser(
        "import", help="convert a calibration folder to rig.json",
        description="Recognise the calibration layout of SRC from its files and write rig.json. Layouts: "
        + "; ".join(f"{k} ({v[1]})" for k, v in LAYOUTS.items()),
    )
    imp.add_argument("src", metavar="SRC", help="calibration folder (e.g. ../shared/realdata/neozhaoliang_svs)")
    imp.add_argument("--out", required=True, metavar="RIG_JSON", help="where to write rig.json")
    imp.add_argument("--layout", choices=sorted(LAYOUTS), help="skip auto-detection")
    show = sub.add_parser("show", help="print a summary of rig.json", description="Print cameras, poses and BEV.")
    show.add_argument("rig", metavar="RIG_JSON")
    return p


def _summary(rig: Rig) -> str:
    lines = [f"rig '{rig.name}': footprint {rig.footprint.length_m:.2f} x {rig.footprint.width_m:.2f} m"]
    for cam in rig:
        x, y, yaw = T_to_se2(cam.T_ego_cam)
        z = cam.T_ego_cam[2, 3]
        axis = cam.T_ego_cam[:3, 2]
        pitch = np.degrees(np.arcsin(-axis[2]))
        w, h = cam.image_size
        lines.append(f"  {cam.name.value:5s} {cam.model.kind:14s} {w}x{h}  at x={x:+.2f} y={y:+.2f} z={z:.2f} m, "
                     f"looking {np.degrees(np.arctan2(axis[1], axis[0])):+.0f} deg, {pitch:.0f} deg down")
    bev = native_bev(rig)
    if bev is not None:
        lines.append(f"  source BEV: {bev.width_px}x{bev.height_px} px at {bev.m_per_px:.4f} m/px")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.rig_command == "import":
        imported = import_rig(args.src, layout=args.layout)
        imported.rig.save(args.out)
        print(f"{imported.kind}: wrote {args.out}")
        print(_summary(imported.rig))
        for cam, r in imported.residual_px.items():
            print(f"  {cam}: pose reproduces the source homography to {r:.2f} BEV px RMS")
        if imported.notes:
            print(f"  note: {imported.notes}")
        return 0
    print(_summary(Rig.load(args.rig)))
    return 0
