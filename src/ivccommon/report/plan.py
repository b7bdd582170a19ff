"""The ranking of filter-placement candidates and a self-contained HTML planning report (plan.json, plan.html).

A candidate is one filter design at one position; a succeeded one brings its stage results: placement.json,
mesh.json, metrics.json (flow) and capture.json. Its score, in [0, 1], is a weighted sum of six sub-scores, each
in [0, 1]:

    score = 0.40 capture + 0.15 flow + 0.15 tilt + 0.10 wall + 0.10 anchoring + 0.10 fit

- capture: the mean over the clot kinds (shape and size) of capture.json's efficiency, captured / released.
- flow: (pressure + stagnation) / 2. pressure: lowest / x, x the candidate's pressure_drop_pa (Pa) and lowest the
  smallest among the succeeded candidates (most of the drop is the renal inflow, the same for all: a ratio, not a
  min–max range, so that 0.1 Pa between candidates stays 0.1 Pa). stagnation: clip(1 − L / 20 mm), L the
  stagnation_length_mm behind the filter (20 mm, about a filter cone's length, an assumed scale).
- tilt: clip(1 − tilt_deg / 15°, 0, 1); more than 15° is clinically significant (hinders retrieval).
- wall: clip(1 − p / 0.5 mm, 0, 1), p the deeper of max_wall_penetration_mm and max_hook_penetration_mm;
  0.5 mm is the assumed vein wall thickness (docs/science.md §5), so a wire through the whole wall scores 0.
- anchoring: min(1, members touching the wall / legs): the wall contacts that hold the device, legs or side rails
  (a VenaTech-like stands on its rails); for a design without legs (a double basket's rails and struts):
  min(1, members touching / 3), three wall contacts being what holds a device centred.
- fit: 1 when vessel_major_diameter_mm and vessel_minor_diameter_mm both lie within the design's
  indicated_caval_diameter_mm, else 0.

A missing input (no capture.json, no stagnation length because the flow mesh had no filter, …) scores its
sub-score, or its half of flow, 0 and the reasons say so. Failed candidates get no score and rank last. The order
is by score (rounded to 1e-4), then mean capture efficiency, then filter and position name. The reasons give one
sentence per sub-score, those where the candidate is furthest ahead of the mean of the succeeded ones (weighted)
first, then the stages' warnings. Shown, not scored: wall shear stress, recirculation volume, contact forces,
prestrain and strain (the placement's warnings name a prestrain above ~6 %).
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Literal

import matplotlib.pyplot as plt
from pydantic import BaseModel

from ivccommon.report.figures import _save

WEIGHTS = {"capture": 0.40, "flow": 0.15, "tilt": 0.15, "wall": 0.10, "anchoring": 0.10, "fit": 0.10}
"""Weight of each sub-score in the score; they sum to 1."""

MIN_WALL_CONTACTS = 3
"""Members touching the wall that hold a device without legs centred (anchoring sub-score 1)."""

STAGNATION_SCALE_MM = 20.0
"""Stagnation length behind the filter that scores 0 (assumed: about a filter cone's length), mm."""

TILT_LIMIT_DEG = 15.0
"""Tilt above which a filter is clinically significantly tilted (docs/science.md §8), degrees."""

WALL_THICKNESS_MM = 0.5
"""Assumed vein wall thickness the penetration is scored against, mm."""

SCORE_DEFINITION = (
    "score = 0.40 capture + 0.15 flow + 0.15 tilt + 0.10 wall + 0.10 anchoring + 0.10 fit, each sub-score in [0, 1]. "
    "capture: mean capture efficiency over the clot kinds. flow: mean of the lowest pressure drop among the candidates "
    "over this one's, and 1 − the stagnation length behind the filter / 20 mm (clipped). "
    "tilt: 1 − tilt / 15°, clipped to [0, 1]. wall: 1 − deepest wire or hook penetration / 0.5 mm (assumed wall "
    "thickness), clipped. anchoring: members touching the wall (legs or rails) per leg, at most 1 (without legs: "
    "members touching / 3, at most 1). fit: 1 if the vessel's major and minor "
    "diameters lie within the design's indicated caval range, else 0. A missing result scores 0 for its part.")

PLAN_ASSUMPTIONS = [
    "the pressure part of the flow sub-score is relative to this plan's lowest pressure drop",
    "a stagnation zone of 20 mm behind the filter scores 0 (an assumed scale, about a filter cone's length)",
    f"the vein wall is {WALL_THICKNESS_MM} mm thick (assumed; no source found)",
    "wall shear stress, recirculation volume, contact forces and strains are shown but not scored",
]

FIGURES = {"mesh": "mesh cut at the filter", "flow": "velocity on cross-sections", "capture": "clot paths and capture"}
"""Figure keys a candidate may bring, with their captions, in report order."""


class PlanCandidate(BaseModel):
    """One filter design at one position, with the contents of its stage results (JSON) and pictures (PNG)."""

    filter: str
    position: str
    state: Literal["succeeded", "failed"]
    error: str | None = None
    placement: dict | None = None
    mesh: dict | None = None
    cfd: dict | None = None
    capture: dict | None = None
    figures: dict[str, Path] = {}


class PlanRanking(BaseModel):
    """One ranked candidate (Pa, mm, degrees): its score, sub-scores and the reasons for its place."""

    rank: int | None
    filter: str
    position: str
    score: float | None
    capture_efficiency: float | None
    pressure_drop_pa: float | None
    tilt_deg: float | None
    stagnation_length_mm: float | None
    max_wall_penetration_mm: float | None
    fits_caval_diameter: bool | None
    sub_scores: dict[str, float]
    reasons: list[str]


class PlanReport(BaseModel):
    """What plan.json records."""

    title: str
    ranking: list[PlanRanking]
    weights: dict[str, float]
    score_definition: str
    assumptions: list[str]
    candidates: int
    succeeded: int


def rank_candidates(candidates: list[PlanCandidate]) -> list[PlanRanking]:
    """Score the candidates (module docstring) and order them, best first, failed ones last."""
    return [row for row, _ in _rank(candidates)]


def write_plan_report(candidates: list[PlanCandidate], out_dir: Path, *, title: str) -> PlanReport:
    """Rank the candidates and write ``out_dir``/plan.json, plan.html (self-contained) and plan_capture.png."""
    pairs = _rank(candidates)
    given = [a for c in candidates if c.capture for a in c.capture.get("assumptions", [])]
    report = PlanReport(title=title, ranking=[row for row, _ in pairs], weights=WEIGHTS,
                        score_definition=SCORE_DEFINITION, assumptions=list(dict.fromkeys(given + PLAN_ASSUMPTIONS)),
                        candidates=len(candidates), succeeded=sum(c.state == "succeeded" for c in candidates))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    chart = _capture_chart(report.ranking, out_dir / "plan_capture.png")
    (out_dir / "plan.json").write_text(report.model_dump_json(indent=2), encoding="utf-8")
    (out_dir / "plan.html").write_text(_html(report, pairs, chart), encoding="utf-8")
    return report


def _rank(candidates: list[PlanCandidate]) -> list[tuple[PlanRanking, PlanCandidate]]:
    done = [c for c in candidates if c.state == "succeeded"]
    drops = [d for c in done if (d := (c.cfd or {}).get("pressure_drop_pa")) is not None]
    assessed = [(c, *_assess(c, min(drops, default=None))) for c in done]
    means = {k: sum(scores[k] for _, scores, _, _ in assessed) / max(1, len(assessed)) for k in WEIGHTS}
    pairs = []
    for c, scores, sentences, notes in assessed:
        order = sorted(WEIGHTS, key=lambda k: (-WEIGHTS[k] * (scores[k] - means[k]), -WEIGHTS[k] * scores[k]))
        placement = c.placement or {}
        row = PlanRanking(
            rank=None, filter=c.filter, position=c.position,
            score=round(sum(WEIGHTS[k] * scores[k] for k in WEIGHTS), 4), capture_efficiency=_capture(c),
            pressure_drop_pa=(c.cfd or {}).get("pressure_drop_pa"), tilt_deg=placement.get("tilt_deg"),
            stagnation_length_mm=(c.cfd or {}).get("stagnation_length_mm"),
            max_wall_penetration_mm=placement.get("max_wall_penetration_mm"),
            fits_caval_diameter=_fits(placement), sub_scores={k: round(scores[k], 4) for k in WEIGHTS},
            reasons=[sentences[k] for k in order] + notes)
        pairs.append((row, c))
    pairs.sort(key=lambda p: (-p[0].score, -(p[0].capture_efficiency or 0.0), p[0].filter, p[0].position))
    for rank, (row, _) in enumerate(pairs, 1):
        row.rank = rank
    failed = sorted((c for c in candidates if c.state != "succeeded"), key=lambda c: (c.filter, c.position))
    return pairs + [(PlanRanking(rank=None, filter=c.filter, position=c.position, score=None, capture_efficiency=None,
                                 pressure_drop_pa=None, tilt_deg=None, stagnation_length_mm=None,
                                 max_wall_penetration_mm=None, fits_caval_diameter=None, sub_scores={},
                                 reasons=[f"failed: {c.error or 'no reason recorded'}"]), c) for c in failed]


def _assess(c: PlanCandidate, lowest_drop: float | None) -> tuple[dict[str, float], dict[str, str], list[str]]:
    """Sub-scores, one sentence per sub-score, and the stages' warnings of a succeeded candidate."""
    scores, says = {}, {}
    efficiency = _capture(c)
    scores["capture"] = efficiency or 0.0
    says["capture"] = ("no capture result: capture scored 0" if efficiency is None else
                       f"captures {efficiency:.0%} of clots on average ("
                       + ", ".join(f"{_kind(r)} {r['efficiency']:.0%}" for r in c.capture["results"]) + ")")
    flow, parts = 0.0, []
    drop, stagnation = (c.cfd or {}).get("pressure_drop_pa"), (c.cfd or {}).get("stagnation_length_mm")
    if drop is None:
        parts.append("no pressure drop: scored 0")
    else:
        lowest = lowest_drop
        share = _clip(lowest / drop) if drop > 0 else 1.0
        flow += share / 2
        parts.append(f"pressure drop {drop:.3g} Pa" + (" (the candidates' lowest)" if drop == lowest else
                                                       f" ({drop / lowest - 1:+.1%} on the lowest)"))
    if stagnation is None:
        parts.append("no stagnation" + (" (the flow mesh has no filter)" if c.cfd else "") + ": scored 0")
    else:
        flow += _clip(1 - stagnation / STAGNATION_SCALE_MM) / 2
        parts.append(f"stagnation {stagnation:.3g} mm behind the filter (of a {STAGNATION_SCALE_MM:g} mm scale)")
    scores["flow"], says["flow"] = flow, "flow: " + "; ".join(parts)
    p = c.placement or {}
    tilt = p.get("tilt_deg")
    scores["tilt"] = 0.0 if tilt is None else _clip(1 - tilt / TILT_LIMIT_DEG)
    says["tilt"] = ("no placement: tilt scored 0" if tilt is None else
                    f"tilt {tilt:.1f}° > {TILT_LIMIT_DEG:g}°: clinically significant, hinders retrieval"
                    if tilt > TILT_LIMIT_DEG else f"tilt {tilt:.1f}° (limit {TILT_LIMIT_DEG:g}°)")
    depths = [d for d in (p.get("max_wall_penetration_mm"), p.get("max_hook_penetration_mm")) if d is not None]
    scores["wall"] = _clip(1 - max(depths) / WALL_THICKNESS_MM) if depths else 0.0
    says["wall"] = (f"deepest wire or hook penetration {max(depths):.2g} mm of a {WALL_THICKNESS_MM:g} mm wall"
                    if depths else "no penetration result: wall safety scored 0")
    members = p.get("members") or []
    legs = sum(m.get("kind") == "leg" for m in members)
    touching = [m for m in members if m.get("in_contact")]
    kinds = ", ".join(sorted({m.get("kind", "?") for m in touching})) or "none"
    if not members:
        scores["anchoring"], says["anchoring"] = 0.0, "no wall contact result: anchoring scored 0"
    elif legs:
        scores["anchoring"] = min(1.0, len(touching) / legs)
        says["anchoring"] = f"{len(touching)} members touch the wall ({kinds}) for its {legs} legs"
    else:
        scores["anchoring"] = min(1.0, len(touching) / MIN_WALL_CONTACTS)
        says["anchoring"] = f"{len(touching)} of its {len(members)} members (it has no legs) touch the wall"
    fits = _fits(p)
    scores["fit"] = 1.0 if fits else 0.0
    says["fit"] = ("no vessel diameters or indicated range: fit scored 0" if fits is None else
                   f"vessel {p['vessel_major_diameter_mm']:.1f} × {p['vessel_minor_diameter_mm']:.1f} mm "
                   + ("within" if fits else "OUTSIDE") + " the indicated {:g}–{:g} mm".format(
                       *p["indicated_caval_diameter_mm"]) + ("" if fits else ": off-label fit, fit scored 0"))
    notes = [] if not c.cfd or c.cfd.get("converged", True) else ["flow: NOT converged, its numbers are uncertain"]
    for stage, result in (("placement", c.placement), ("mesh", c.mesh), ("flow", c.cfd), ("capture", c.capture)):
        notes += [f"{stage}: {w}" for w in (result or {}).get("warnings", [])]
    return scores, says, notes


def _capture(c: PlanCandidate) -> float | None:
    results = (c.capture or {}).get("results") or []
    return sum(r["efficiency"] for r in results) / len(results) if results else None


def _fits(placement: dict) -> bool | None:
    keys = ("indicated_caval_diameter_mm", "vessel_major_diameter_mm", "vessel_minor_diameter_mm")
    if any(placement.get(k) is None for k in keys):
        return None
    low, high = placement[keys[0]]
    return all(low <= placement[k] <= high for k in keys[1:])


def _clip(x: float) -> float:
    return min(1.0, max(0.0, x))


def _kind(result: dict) -> str:
    size = f"{result['diameter_mm']:g}" + (f" × {result['length_mm']:g}" if result["shape"] == "cylinder" else "")
    return f"{result['shape']} {size} mm"


def _capture_chart(ranking: list[PlanRanking], path: Path) -> Path:
    """A PNG of each candidate's mean capture efficiency (%), best ranked on top."""
    figure, axis = plt.subplots(figsize=(6.5, 1.0 + 0.45 * len(ranking)))
    shares = [(row.capture_efficiency or 0.0) * 100 for row in ranking][::-1]
    axis.barh(range(len(ranking)), shares, color="tab:red")
    axis.set_yticks(range(len(ranking)), [f"{_place(row)}{row.filter}, {row.position}" for row in ranking][::-1])
    for y, row in enumerate(ranking[::-1]):
        text = f"{shares[y]:.0f} %" if row.capture_efficiency is not None else "no capture" if row.rank else "failed"
        axis.text(shares[y] + 1, y, text, va="center", fontsize=8)
    axis.set_xlim(0, 110)
    axis.set_xlabel("captured, % of released clots (mean over clot kinds)")
    axis.set_title("capture efficiency per candidate")
    figure.tight_layout()
    return _save(figure, path)


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"><figcaption>' \
           f'{html.escape(alt)}</figcaption></figure>'


def _place(row: PlanRanking) -> str:
    return f"{row.rank}. " if row.rank else "failed: "


def _num(value, fmt: str = ".3g", unit: str = "") -> str:
    return "—" if value is None else f"{value:{fmt}}{unit}"


def _key_numbers(row: PlanRanking, c: PlanCandidate) -> list[tuple[str, str]]:
    p, cfd, mesh = c.placement or {}, c.cfd or {}, c.mesh or {}
    numbers = [("score", _num(row.score, ".2f"))]
    numbers += [(f"capture, {_kind(r)}", f"{r['efficiency']:.0%} ({r['captured']}/{r['released']}; 95 % "
                 f"{r['ci95'][0]:.0%}–{r['ci95'][1]:.0%})") for r in (c.capture or {}).get("results", [])]
    wss = {patch: f"{v['mean']:.3g} / {v['max']:.3g} Pa" for patch, v in cfd.get("wss_pa", {}).items()}
    numbers += [("pressure drop", _num(row.pressure_drop_pa, ".3g", " Pa")),
                ("stagnation behind the filter", _num(row.stagnation_length_mm, ".3g", " mm")),
                ("recirculation volume", _num(cfd.get("recirculation_volume_mm3"), ".3g", " mm³"))]
    numbers += [(f"wall shear mean / max, {patch}", text) for patch, text in wss.items()]
    numbers += [("tilt", _num(row.tilt_deg, ".1f", "°")),
                ("deepest wall / hook penetration", f"{_num(row.max_wall_penetration_mm, '.2g')} / "
                 f"{_num(p.get('max_hook_penetration_mm'), '.2g')} mm"),
                ("legs touching the wall", f"{_num(p.get('legs_in_contact'), 'd')} of {_num(p.get('legs'), 'd')}"),
                ("mean leg contact force", _num(p.get("leg_force_mean_n"), ".3f", " N")),
                ("prestrain (sheathed) / strain (deployed)", f"{_num(p.get('prestrain_max'), '.2%')} / "
                 f"{_num(p.get('strain_max'), '.2%')}"),
                ("vessel major × minor / indicated", f"{_num(p.get('vessel_major_diameter_mm'), '.1f')} × "
                 f"{_num(p.get('vessel_minor_diameter_mm'), '.1f')} mm / "
                 + ("—" if not p.get("indicated_caval_diameter_mm") else
                    "{:g}–{:g} mm".format(*p["indicated_caval_diameter_mm"]))),
                ("share of the wires in the flow mesh", _num(mesh.get("filter_kept_share"), ".0%"))]
    return numbers


CSS = """body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:3px 7px;text-align:left}
th{background:#eee}.failed{color:#a00}.headline{background:#eef6ee;border:1px solid #8b8;padding:.5em 1em}
figure{display:inline-block;margin:.3em}img{max-width:100%}figcaption{font-size:85%;color:#555}"""


def _html(report: PlanReport, pairs: list[tuple[PlanRanking, PlanCandidate]], chart: Path) -> str:
    e = html.escape
    rows = [row for row, _ in pairs]
    best = rows[0] if rows and rows[0].rank == 1 else None
    if best is None:
        headline = "<p>No candidate succeeded: no recommendation.</p>"
    else:
        means = {k: sum(r.sub_scores[k] for r in rows if r.rank) / report.succeeded for k in WEIGHTS}
        ahead = sum(WEIGHTS[k] * (best.sub_scores[k] - means[k]) > 1e-3 for k in WEIGHTS)  # its lead, as ordered
        runner = (f", ahead of {e(rows[1].filter)}, {e(rows[1].position)} ({rows[1].score:.2f})"
                  if report.succeeded > 1 else "")
        headline = (f"<p><b>Recommended: {e(best.filter)}, {e(best.position)}</b> "
                    f"(score {best.score:.2f} of 1{runner})</p>"
                    "<ul>" + "".join(f"<li>{e(r)}</li>" for r in best.reasons[:min(3, ahead) or 2]) + "</ul>")
    head = ("rank", "filter", "position", "score", "capture", "pressure drop (Pa)", "tilt (°)", "stagnation (mm)",
            "penetration (mm)", "fits", "state")
    table = "".join(
        f"<tr{'' if r.rank else ' class=failed'}><td>{_num(r.rank, 'd')}</td><td>{e(r.filter)}</td>"
        f"<td>{e(r.position)}</td><td>{_num(r.score, '.2f')}</td><td>{_num(r.capture_efficiency, '.0%')}</td>"
        f"<td>{_num(r.pressure_drop_pa)}</td><td>{_num(r.tilt_deg, '.1f')}</td><td>{_num(r.stagnation_length_mm)}</td>"
        f"<td>{_num(r.max_wall_penetration_mm, '.2g')}</td>"
        f"<td>{'—' if r.fits_caval_diameter is None else 'yes' if r.fits_caval_diameter else 'NO'}</td>"
        f"<td>{'succeeded' if r.rank else e(r.reasons[0])}</td></tr>" for r in rows)
    ranking = "".join(f"<li><b>{_place(r)}{e(r.filter)}, {e(r.position)}</b> — {_num(r.score, '.2f')}<ul>"
                      + "".join(f"<li>{e(t)}</li>" for t in r.reasons) + "</ul></li>" for r in rows)
    sections = []
    for row, c in pairs:
        pictures = "".join(_img(c.figures[k], f"{c.filter}, {c.position}: {caption}") for k, caption in FIGURES.items()
                           if k in c.figures and Path(c.figures[k]).is_file())
        numbers = ("<table>" + "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in _key_numbers(row, c))
                   + "</table>") if row.rank else f"<p class=failed>{e(row.reasons[0])}</p>"
        sections.append(f"<h3>{_place(row)}{e(row.filter)}, {e(row.position)}</h3>{numbers}"
                        f"{pictures or '<p>No pictures.</p>'}")
    weights = "".join(f"<tr><th>{e(k)}</th><td>{w:.2f}</td></tr>" for k, w in report.weights.items())
    return (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>{e(report.title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{e(report.title)}</h1>"
            f"<p>{report.succeeded} of {report.candidates} candidates succeeded.</p>"
            f"<div class=headline><h2>Recommendation</h2>{headline}</div>"
            f"<h2>Comparison</h2><table><tr>{''.join(f'<th>{e(h)}</th>' for h in head)}</tr>{table}</table>"
            f"{_img(chart, 'mean capture efficiency per candidate')}"
            f"<h2>Ranking and reasons</h2><ul>{ranking}</ul><h2>Candidates</h2>{''.join(sections)}"
            f"<h2>Score</h2><p>{e(report.score_definition)}</p><table>{weights}</table>"
            f"<h2>Assumptions</h2><ul>{''.join(f'<li>{e(a)}</li>' for a in report.assumptions)}</ul></body></html>")
