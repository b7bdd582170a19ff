"""Every catalog design placed in every phantom anatomy with default settings (no manual tuning).

    .venv/bin/python benchmarks/placement_catalog.py [--designs g2x-like,...] [--anatomies idealized,...]
                                                     [--rigid] [--tissue-support 5e-4] [--case-timeout-s 600]
                                                     [--results NAME]

For each anatomy of :data:`ivccommon.imaging.phantom.ALL_ANATOMIES`: ``make_phantom(anatomy)`` →
:func:`ivccommon.pipeline.build_surface` of the truth label → ``compute_centerline(truth)`` →
:func:`ivccommon.placement.site.placement_site` with default :class:`PlacementParams` (apex 2 mm below
the lowest renal vein, 3 mm sheath, elastic wall on the default tissue support; ``--rigid`` for a rigid wall,
``--tissue-support`` for another support). Each design is crimped
once (:func:`~ivccommon.placement.deploy.crimp_for_placement`) and placed in every anatomy
(:func:`~ivccommon.placement.deploy.place_filter`). Per case: success or the error (type and message),
tilt, penetration, min/max leg force, wall displacement, warnings, the time and the last progress
message (where a failed or stopped case was). Results go to
benchmarks/results/placement_catalog.json (``--results NAME``: NAME.json, for runs side by side),
rewritten after every case (a long run can be read while it goes on). A case still running after
``--case-timeout-s`` is stopped and recorded as timed out (a placement the service could not return
in reasonable time is a failure too).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
import traceback
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # dense work is small; threads only contend on 2 cores
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import save  # noqa: E402
from placement import phantom_case, summary  # noqa: E402

from ivccommon.devices import catalog_design, catalog_names  # noqa: E402
from ivccommon.imaging.phantom import ALL_ANATOMIES  # noqa: E402
from ivccommon.placement.deploy import crimp_for_placement, place_filter  # noqa: E402
from ivccommon.placement.site import placement_site  # noqa: E402
from ivccommon.schemas import PlacementParams, VesselWallParams  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--designs", default=",".join(catalog_names()))
    parser.add_argument("--anatomies", default=",".join(ALL_ANATOMIES))
    parser.add_argument("--rigid", action="store_true", help="a rigid vessel wall instead of the elastic one")
    parser.add_argument("--tissue-support", type=float, default=VesselWallParams().tissue_support_n_per_mm3,
                        help="the tissue around the vein, N/mm³ (VesselWallParams.tissue_support_n_per_mm3)")
    parser.add_argument("--case-timeout-s", type=int, default=600, help="stop a case after this many seconds")
    parser.add_argument("--results", default="placement_catalog", help="results file name (without .json)")
    args = parser.parse_args()
    signal.signal(signal.SIGALRM, _time_out)
    params = PlacementParams(wall=VesselWallParams(deformable=not args.rigid,
                                                 tissue_support_n_per_mm3=args.tissue_support))
    designs = [d for d in args.designs.split(",") if d]
    anatomies = [a for a in args.anatomies.split(",") if a]
    payload: dict = {"params": params.model_dump(mode="json"), "designs": designs, "anatomies": anatomies,
                     "case_timeout_s": args.case_timeout_s,
                     "vessels": {}, "crimps": {}, "cases": []}

    vessels = {}
    for anatomy in anatomies:
        start = time.perf_counter()
        try:
            vessels[anatomy] = phantom_case(anatomy)[:2]
            payload["vessels"][anatomy] = {"ok": True, "seconds": round(time.perf_counter() - start, 2),
                                           "triangles": int(len(vessels[anatomy][0].faces))}
        except Exception as error:  # the surface or the centerline: reported, the anatomy skipped
            payload["vessels"][anatomy] = {"ok": False, "error": f"{type(error).__name__}: {error}"}
        print(anatomy, payload["vessels"][anatomy], flush=True)

    for name in designs:
        design = catalog_design(name)
        start = time.perf_counter()
        try:
            crimped = crimp_for_placement(design, params)
            payload["crimps"][name] = {"ok": True, "seconds": round(time.perf_counter() - start, 2),
                                       "prestrain": round(crimped.figures.prestrain, 6)}
        except Exception as error:
            crimped = None
            payload["crimps"][name] = {"ok": False, "error": f"{type(error).__name__}: {error}"}
        print(name, payload["crimps"][name], flush=True)
        for anatomy in anatomies:
            case: dict = {"design": name, "anatomy": anatomy}
            if anatomy not in vessels or crimped is None:
                case.update(ok=False, error="no vessel" if anatomy not in vessels else "no crimp")
            else:
                surface, centerline = vessels[anatomy]
                start = time.perf_counter()
                signal.alarm(args.case_timeout_s)
                try:
                    site = placement_site(centerline, params, design)
                    case["site_warnings"] = site.warnings
                    def note(fraction: float, message: str, c: dict = case) -> None:
                        c["last_progress"] = message

                    result = place_filter(surface, design, site, params, crimped=crimped, progress=note).result
                    case.update(ok=True, seconds=round(time.perf_counter() - start, 2), **summary(result))
                except Exception as error:
                    case.update(ok=False, seconds=round(time.perf_counter() - start, 2),
                                error=f"{type(error).__name__}: {error}",
                                where=traceback.format_exc(limit=-2).splitlines()[-3:])
                finally:
                    signal.alarm(0)
            payload["cases"].append(case)
            print({k: v for k, v in case.items() if k not in ("warnings", "phases_s", "where")}, flush=True)
            payload["succeeded"] = sum(1 for c in payload["cases"] if c.get("ok"))
            save(args.results, payload)
    print(f"written {save(args.results, payload)}")


def _time_out(signum, frame) -> None:
    raise TimeoutError("the case ran longer than --case-timeout-s")


if __name__ == "__main__":
    main()
