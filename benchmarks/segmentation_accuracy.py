"""Accuracy of every segmentation method on every phantom, both resolutions, noise 10/20/30 HU.

    .venv/bin/python benchmarks/segmentation_accuracy.py [--resolutions patient,idealized]

For each anatomy (the five variants and the touching-aorta leak case) × resolution × noise, the
phantom is built once (random seed 0) and segmented by:

- ``region-growing`` and ``gradient-growing`` from all the phantom's seeds, defaults;
- ``level-set``: level-set refinement of region growing, defaults;
- ``intelligent-scissors`` from the simulated user (4 points on each of 10 slices of the
  infrarenal IVC); scored against the truth of the infrarenal IVC on the slices between the first
  and last marked slice, the part it segments.

Scores: Dice, 95th-percentile Hausdorff distance (mm), relative volume error, seconds, aorta voxels
labelled as a fraction of the truth volume, and at patient resolution for the seeded methods
whether both renal veins are present (the centerline's branch report). Results go to
benchmarks/results/segmentation_accuracy.json (rewritten after every phantom, so a long run keeps
what it has measured; a run over some resolutions or anatomies replaces only their rows); a table is
printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, save  # noqa: E402

from ivccommon.errors import IvcError  # noqa: E402
from ivccommon.imaging.phantom import ALL_ANATOMIES, RESOLUTIONS, TISSUE_LABELS, make_phantom  # noqa: E402
from ivccommon.imaging.phantom_user import simulated_scissors_user  # noqa: E402
from ivccommon.pipeline import find_centerline, segment  # noqa: E402
from ivccommon.schemas import CenterlineParams, SegmentationParams  # noqa: E402
from ivccommon.segmentation.metrics import agreement  # noqa: E402

NOISE_HU = (10.0, 20.0, 30.0)
SEEDED = ("region-growing", "gradient-growing", "level-set")


def score_phantom(anatomy: str, resolution: str, noise_hu: float) -> list[dict]:
    phantom = make_phantom(anatomy, resolution, noise_hu=noise_hu, random_seed=0)
    truth = phantom.truth.array.astype(bool)
    arterial = phantom.tissue.array == TISSUE_LABELS["artery"]
    seeds = list(phantom.info.seeds.values())
    rows = []
    for method in (*SEEDED, "intelligent-scissors"):
        row = {"anatomy": anatomy, "resolution": resolution, "noise_hu": noise_hu, "method": method}
        reference = truth
        try:
            if method == "intelligent-scissors":
                masks, points = simulated_scissors_user(phantom)
                params = SegmentationParams(method=method, control_points=points)
                reference = np.zeros_like(truth)
                for k in range(min(points), max(points) + 1):
                    reference[k] = masks[k]
            else:
                params = SegmentationParams(method=method, seeds_mm=seeds)
            start = time.perf_counter()
            label = segment(phantom.ct, params)
            row["seconds"] = round(time.perf_counter() - start, 2)
        except IvcError as error:
            rows.append({**row, "error": str(error)})
            continue
        result = label.array.astype(bool)
        row.update(agreement(result, reference, phantom.ct.spacing_mm).model_dump())
        row["aorta_fraction"] = round(np.count_nonzero(result & arterial) / np.count_nonzero(truth), 5)
        if method in SEEDED and resolution == "patient":
            try:
                found = find_centerline(label, CenterlineParams()).measurements.found
                row["both_renal_veins"] = bool(found.renal_left and found.renal_right)
                row["missing"] = found.missing
            except IvcError as error:
                row["both_renal_veins"], row["missing"] = False, [f"no centerline: {error}"]
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", default=",".join(RESOLUTIONS), help="comma-separated resolutions")
    parser.add_argument("--anatomies", default=",".join(ALL_ANATOMIES), help="comma-separated anatomies")
    parser.add_argument("--table", action="store_true", help="print the saved results as Markdown tables and stop")
    args = parser.parse_args()
    rows = _previous_rows()
    if args.table:
        print(markdown_tables(sorted(rows.values(), key=_order)))
        return
    for resolution in args.resolutions.split(","):
        for anatomy in args.anatomies.split(","):
            for noise in NOISE_HU:
                new = score_phantom(anatomy, resolution, noise)
                rows = {**rows, **{_key(row): row for row in new}}
                save("segmentation_accuracy", {"rows": sorted(rows.values(), key=_order)})
                for row in new:
                    print(_line(row), flush=True)


def markdown_tables(rows: list[dict]) -> str:
    """One table per resolution: a row per anatomy and noise, a cell per method (Dice, HD95 mm, volume %)."""
    methods = (*SEEDED, "intelligent-scissors")
    out = []
    for resolution in RESOLUTIONS:
        mine = [r for r in rows if r["resolution"] == resolution]
        if not mine:
            continue
        out += [f"`{resolution}` resolution — each cell: Dice / HD95 (mm) / volume error (%)", "",
                "| anatomy | noise (HU) | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
        cases = sorted({(r["anatomy"], r["noise_hu"]) for r in mine},
                       key=lambda c: (ALL_ANATOMIES.index(c[0]), c[1]))
        for anatomy, noise in cases:
            cells = []
            for method in methods:
                row = next((r for r in mine if (r["anatomy"], r["noise_hu"], r["method"]) == (anatomy, noise, method)),
                           None)
                if row is None or "error" in row:
                    cells.append("failed" if row else "—")
                    continue
                renal = " †" if row.get("both_renal_veins") is False else ""
                cells.append(f"{row['dice']:.3f} / {row['hd95_mm']:.2f} / {100 * row['volume_error']:+.1f}{renal}")
            out.append(f"| {anatomy} | {noise:.0f} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def _key(row: dict) -> tuple:
    return row["anatomy"], row["resolution"], row["noise_hu"], row["method"]


def _order(row: dict) -> tuple:
    methods = (*SEEDED, "intelligent-scissors")
    return (list(RESOLUTIONS).index(row["resolution"]), ALL_ANATOMIES.index(row["anatomy"]), row["noise_hu"],
            methods.index(row["method"]))


def _previous_rows() -> dict[tuple, dict]:
    """Rows of an earlier run, so a run over some phantoms updates only theirs."""
    path = RESULTS / "segmentation_accuracy.json"
    if not path.is_file():
        return {}
    return {_key(row): row for row in json.loads(path.read_text())["rows"]}


def _line(row: dict) -> str:
    head = f"{row['anatomy']:15s} {row['resolution']:9s} {row['noise_hu']:4.0f} {row['method']:21s}"
    if "error" in row:
        return f"{head} failed: {row['error']}"
    renal = {True: "both renals", False: f"missing {row.get('missing')}", None: ""}[row.get("both_renal_veins")]
    return (f"{head} Dice {row['dice']:.3f}  HD95 {row['hd95_mm']:5.2f} mm  volume {100 * row['volume_error']:+5.1f}%  "
            f"aorta {100 * row['aorta_fraction']:.2f}%  {row['seconds']:6.1f} s  {renal}")


if __name__ == "__main__":
    main()
