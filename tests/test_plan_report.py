"""The plan: ranking of filter-placement candidates from real stage results (tests/data/plan, copied from a run on a
20 mm tube) and the self-contained HTML report."""

from __future__ import annotations

import base64
import copy
import html
import json
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from ivccommon.report.plan import (  # noqa: E402
    COMPARISON,
    PDF_COMPARISON,
    PDF_MARGIN_IN,
    WEIGHTS,
    PlanCandidate,
    PlanReport,
    _comparison,
    _pdf_pages,
    _rank,
    _recommendation,
    _sections,
    rank_candidates,
    write_plan_report,
)

DATA = Path(__file__).parent / "data" / "plan"
DATA_URI = re.compile(r"data:image/png;base64,[A-Za-z0-9+/=]+")
PDF_PAGE = re.compile(rb"/Type\s*/Page(?!s)")


def load(name: str) -> dict:
    return json.loads((DATA / name).read_text())


def candidate(design: str = "greenfield-like", position: str = "2 mm below renal", *, capture: str | None = "",
              **changes) -> PlanCandidate:
    """A succeeded candidate from the real results of ``design`` (capture: a capture.json, "" for the design's own,
    None for none); ``changes`` override placement keys."""
    placement = load(f"placement-{design}.json") | changes
    capture = f"capture-{design}.json" if capture == "" else capture
    return PlanCandidate(filter=design, position=position, state="succeeded", placement=placement,
                         mesh=load("mesh.json"), cfd=load("metrics.json"), capture=load(capture) if capture else None)


def with_efficiencies(c: PlanCandidate, *efficiencies: float) -> PlanCandidate:
    c = c.model_copy(deep=True)
    for result, efficiency in zip(c.capture["results"], efficiencies, strict=True):
        result["efficiency"] = efficiency
    return c


def failed(design: str = "denali-like") -> PlanCandidate:
    return PlanCandidate(filter=design, position="2 mm below renal", state="failed",
                         error="place: the vessel is narrower than the sheath (3.0 mm)")


@pytest.fixture
def pictures(tmp_path) -> dict[str, Path]:
    """Small stand-ins for mesh.png and slices.png (the real ones are too big to keep), and the real capture.png."""
    made = {"capture": DATA / "capture-greenfield-like.png"}
    for key in ("mesh", "flow"):
        figure, axis = plt.subplots(figsize=(2, 1.5))
        axis.plot([0, 1], [1, 0])
        figure.savefig(tmp_path / f"{key}.png", dpi=50)
        plt.close(figure)
        made[key] = tmp_path / f"{key}.png"
    return made


def test_the_real_results_score_within_bounds_and_as_the_weighted_sum():
    rows = rank_candidates([candidate(), candidate("venatech-like"), candidate("g2x-like", capture=None)])
    assert math.isclose(sum(WEIGHTS.values()), 1.0)
    assert [r.rank for r in rows] == [1, 2, 3]
    for row in rows:
        assert set(row.sub_scores) == set(WEIGHTS)
        assert all(0.0 <= s <= 1.0 for s in row.sub_scores.values())
        assert 0.0 <= row.score <= 1.0
        assert row.score == pytest.approx(sum(WEIGHTS[k] * row.sub_scores[k] for k in WEIGHTS), abs=1e-3)
    by_name = {r.filter: r for r in rows}
    assert by_name["greenfield-like"].capture_efficiency == pytest.approx((0.25 + 0.42) / 2)
    assert by_name["greenfield-like"].fits_caval_diameter is True
    # its 6 legs stay off the wall, its 6 side rails hold it: anchored by the rails, and the placement's warning shown
    assert by_name["venatech-like"].sub_scores["anchoring"] == 1.0
    assert any("6 members touch the wall (rail) for its 6 legs" in r for r in by_name["venatech-like"].reasons)
    assert any("poor anchoring" in r and r.startswith("placement: ") for r in by_name["venatech-like"].reasons)
    # The flow results carry no stagnation length (no filter in that mesh): half of flow scores 0, and it says so.
    assert all(r.sub_scores["flow"] == 0.5 and any("no stagnation" in t for t in r.reasons) for r in rows)


def test_a_better_capture_otherwise_equal_ranks_higher():
    worse, better = candidate(position="A"), with_efficiencies(candidate(position="B"), 0.6, 0.9)
    rows = rank_candidates([worse, better])
    assert [r.position for r in rows] == ["B", "A"]
    assert rows[0].sub_scores["capture"] == pytest.approx(0.75)
    assert {k: v for k, v in rows[0].sub_scores.items() if k != "capture"} == \
        {k: v for k, v in rows[1].sub_scores.items() if k != "capture"}
    assert rows[0].score - rows[1].score == pytest.approx(WEIGHTS["capture"] * (0.75 - 0.335), abs=1e-4)


def test_a_tilted_candidate_loses_and_its_reasons_name_the_tilt():
    straight, tilted = candidate(position="straight"), candidate(position="tilted", tilt_deg=20.0)
    rows = rank_candidates([tilted, straight])
    assert [r.position for r in rows] == ["straight", "tilted"]
    assert rows[1].tilt_deg == 20.0 and rows[1].sub_scores["tilt"] == 0.0
    assert any("20.0°" in r and "15°" in r and "clinically significant" in r for r in rows[1].reasons)
    assert not any("clinically significant" in r for r in rows[0].reasons)
    assert rank_candidates([candidate(tilt_deg=7.5)])[0].sub_scores["tilt"] == pytest.approx(0.5)


def test_a_failed_candidate_ranks_last_with_its_error():
    rows = rank_candidates([failed("a-first-by-name"), candidate("venatech-like"), candidate()])
    last = rows[-1]
    assert (last.filter, last.rank, last.score, last.sub_scores) == ("a-first-by-name", None, None, {})
    assert last.reasons == ["failed: place: the vessel is narrower than the sheath (3.0 mm)"]
    assert [r.rank for r in rows[:-1]] == [1, 2]


def test_missing_results_score_zero_and_say_so():
    bare = PlanCandidate(filter="g2x-like", position="p", state="succeeded")
    row = rank_candidates([bare])[0]
    assert row.score == 0.0 and set(row.sub_scores.values()) == {0.0}
    assert row.capture_efficiency is None and row.fits_caval_diameter is None
    text = " | ".join(row.reasons)
    for phrase in ("no capture result", "no pressure drop", "no placement", "no penetration result",
                   "no wall contact result", "fit scored 0"):
        assert phrase in text


def test_flow_scores_the_pressure_drop_against_the_lowest_and_the_stagnation_against_20_mm():
    rows = []
    for name, drop, stagnation in (("a", 60.0, 0.0), ("b", 60.6, 10.0), ("c", 120.0, 30.0)):
        c = candidate(position=name)
        c.cfd = c.cfd | {"pressure_drop_pa": drop, "stagnation_length_mm": stagnation}
        rows.append(c)
    flow = {r.position: r.sub_scores["flow"] for r in rank_candidates(rows)}
    # (lowest / drop + clip(1 - L / 20 mm)) / 2: 1 % more drop costs 1 %, not the whole range
    assert flow == pytest.approx({"a": 1.0, "b": (60 / 60.6 + 0.5) / 2, "c": 0.25}, abs=1e-4)


def test_fit_wall_and_hooks():
    off_label = rank_candidates([candidate(vessel_major_diameter_mm=30.0)])[0]
    assert off_label.fits_caval_diameter is False and off_label.sub_scores["fit"] == 0.0
    assert any("OUTSIDE the indicated 15–28 mm" in r for r in off_label.reasons)
    assert rank_candidates([candidate(max_wall_penetration_mm=0.25)])[0].sub_scores["wall"] == pytest.approx(0.5)
    hooked = candidate(max_wall_penetration_mm=0.1, max_hook_penetration_mm=0.6)
    assert rank_candidates([hooked])[0].sub_scores["wall"] == 0.0


def test_ties_break_on_capture_then_name():
    # +0.0375 capture (+0.015) against 1.5° of tilt (−0.015): the same score, the better capture first.
    more_capture = with_efficiencies(candidate(position="z", tilt_deg=1.5), 0.2875, 0.4575)
    rows = rank_candidates([candidate(position="y"), more_capture])
    assert rows[0].score == rows[1].score
    assert [r.position for r in rows] == ["z", "y"]
    same = [candidate(position="b"), candidate(position="a")]
    for order in (same, same[::-1]):
        assert [r.position for r in rank_candidates(order)] == ["a", "b"]


def test_the_report_is_self_contained_and_complete(tmp_path, pictures):
    best = candidate(position="2 mm below renal")
    best.figures = dict(pictures)
    venatech = candidate("venatech-like", position="10 mm below <renal>")
    venatech.figures = {"mesh": pictures["mesh"], "capture": tmp_path / "never-made.png"}
    candidates = [venatech, best, candidate("g2x-like", capture=None), failed()]
    report = write_plan_report(candidates, tmp_path / "plan", title="IVC plan <patient 7>")

    assert (report.candidates, report.succeeded) == (4, 3)
    assert report.ranking[0].filter == "greenfield-like" and report.ranking[-1].filter == "denali-like"
    assert PlanReport.model_validate_json((tmp_path / "plan" / "plan.json").read_text()) == report
    assert set(load("capture-greenfield-like.json")["assumptions"]) < set(report.assumptions)
    assert math.isclose(sum(report.weights.values()), 1.0) and "0.40 capture" in report.score_definition

    page = (tmp_path / "plan" / "plan.html").read_text(encoding="utf-8")
    images = DATA_URI.findall(page)
    assert len(images) == page.count("<img") == 3 + 1 + 1  # best's three, venatech's mesh, the capture chart
    assert all(base64.b64decode(uri.split(",", 1)[1])[:4] == b"\x89PNG" for uri in images)
    text = DATA_URI.sub("", page)
    assert "http" not in text and 'src="/' not in text and "<link" not in text and "url(" not in text
    assert re.findall(r'src="([^"]*)"', page) == images
    assert "IVC plan &lt;patient 7&gt;" in text and "<patient 7>" not in text
    assert "10 mm below &lt;renal&gt;" in text
    for c in candidates:
        assert c.filter in text
    assert "the vessel is narrower than the sheath (3.0 mm)" in text
    headline = text.split("<h2>Recommendation</h2>", 1)[1].split("</div>", 1)[0]
    assert "Recommended: greenfield-like, 2 mm below renal" in headline
    assert report.ranking[0].reasons[0] in headline
    for heading in ("Comparison", "Ranking and reasons", "Candidates", "Score", "Assumptions"):
        assert f"<h2>{heading}</h2>" in text


def test_a_report_without_any_success_recommends_nothing(tmp_path):
    report = write_plan_report([failed()], tmp_path, title="plan")
    assert report.succeeded == 0 and report.ranking[0].rank is None
    page = DATA_URI.sub("", (tmp_path / "plan.html").read_text(encoding="utf-8"))
    assert "no recommendation" in page and "denali-like" in page


def test_inputs_are_not_modified():
    c = candidate()
    before = copy.deepcopy(c.model_dump())
    rank_candidates([c, candidate(position="other", tilt_deg=3.0)])
    assert c.model_dump() == before


def test_a_design_without_legs_is_anchored_by_its_wall_contacts():
    """The double basket's real placement: 6 of its 42 rails and struts touch the wall, which holds it (anchoring 1),
    not the 6/42 a share of legs would give."""
    basket = candidate("trapease-like", capture="capture-greenfield-like.json")
    row = rank_candidates([basket])[0]
    assert row.sub_scores["anchoring"] == 1.0
    assert any("it has no legs" in reason for reason in row.reasons)
    members = basket.placement["members"]
    touching = [i for i, m in enumerate(members) if m["in_contact"]]
    fewer = candidate("trapease-like", capture="capture-greenfield-like.json", members=[
        m | {"in_contact": m["in_contact"] and i in touching[:2]} for i, m in enumerate(members)])
    assert rank_candidates([fewer])[0].sub_scores["anchoring"] == pytest.approx(2 / 3, abs=1e-4)  # rounded


def a_plan(tmp_path: Path, pictures: dict[str, Path]) -> list[PlanCandidate]:
    """The best with its three pictures, one with its mesh picture and a capture picture never made, one without
    capture or pictures, and a failed one."""
    best = candidate(position="2 mm below renal")
    best.figures = dict(pictures)
    venatech = candidate("venatech-like", position="10 mm below <renal>")
    venatech.figures = {"mesh": pictures["mesh"], "capture": tmp_path / "never-made.png"}
    return [venatech, best, candidate("g2x-like", capture=None), failed()]


def pdf_pages(candidates: list[PlanCandidate], out: Path) -> tuple[PlanReport, list]:
    """The report written to ``out`` and the PDF's pages (figures), laid out again from the same inputs."""
    report = write_plan_report(candidates, out, title="IVC plan <patient 7>")
    return report, list(_pdf_pages(report, _rank(candidates), out / "plan_capture.png"))


def page_text(figure) -> str:
    """All the text drawn on a page, each piece's lines joined by single spaces."""
    return " | ".join(" ".join(t.get_text().split()) for t in figure.findobj(Text) if t.get_text())


def flat(text: str) -> str:
    return " ".join(text.split())


def test_the_pdf_has_the_summary_a_page_per_candidate_and_the_score(tmp_path, pictures):
    candidates = a_plan(tmp_path, pictures)
    report, pages = pdf_pages(candidates, tmp_path / "plan")
    data = (tmp_path / "plan" / "plan.pdf").read_bytes()
    assert data.startswith(b"%PDF") and data.rstrip().endswith(b"%%EOF")
    assert len(PDF_PAGE.findall(data)) == len(pages) == 1 + len(candidates) + 1
    assert b"/Subject (IVC filter planning report)" in data and b"/Creator (ivc)" in data
    assert b"/Title (IVC plan <patient 7>)" in data and b"/CreationDate" not in data
    # the pictures the HTML embeds: the capture chart; the best's three; venatech's mesh (its capture.png is missing)
    assert len(re.findall(rb"/Subtype\s*/Image", data)) == 1 + 3 + 1
    assert [len(page.axes) for page in pages] == [1, 3, 1, 0, 0, 0]

    texts = [page_text(page) for page in pages]
    first = texts[0]
    assert "IVC plan <patient 7>" in first and "3 of 4 candidates succeeded." in first
    assert "Recommended: greenfield-like, 2 mm below renal" in first
    assert flat(report.ranking[0].reasons[0]) in first
    for c in candidates:
        assert c.filter in first
    assert "failed: place: the vessel is narrower than the sheath (3.0 mm)" in first
    headings = [f"{r.rank}. " if r.rank else "failed: " for r in report.ranking]
    for text, row, place in zip(texts[1:-1], report.ranking, headings, strict=True):
        assert text.startswith(f"{place}{row.filter}, {row.position} |"), text[:80]
    assert "10 mm below <renal>" in texts[2]
    assert texts[-1].startswith("Score |") and flat(report.score_definition) in texts[-1]
    for assumption in report.assumptions:
        assert flat(assumption) in texts[-1]


def test_the_html_and_the_pdf_say_the_same(tmp_path, pictures):
    candidates = a_plan(tmp_path, pictures)
    report, pages = pdf_pages(candidates, tmp_path / "plan")
    page = DATA_URI.sub("", (tmp_path / "plan" / "plan.html").read_text(encoding="utf-8"))
    html_text = flat(html.unescape(re.sub(r"<[^>]+>", " ", page.split("<body>", 1)[1])))
    pdf_text = " | ".join(page_text(p) for p in pages)
    pairs = _rank(candidates)
    rows = [row for row, _ in pairs]
    advice = _recommendation(report, rows)
    said = [advice.lead, advice.detail, *advice.reasons, report.score_definition, *report.assumptions]
    shown = [COMPARISON.index(name) for name in PDF_COMPARISON if name != "main reasons"]  # that one is shortened
    said += [cells[i] for cells in _comparison(rows) for i in shown]
    for section in _sections(pairs):
        said += [section.heading, *(k for k, _ in section.numbers), *(v for _, v in section.numbers),
                 *(caption for _, caption in section.pictures)]
        said += [section.failure] if section.failure else section.reasons
    assert len(said) > 80
    for text in said:
        assert flat(text) in html_text, text
        assert flat(text) in pdf_text, text
    assert "Recommended: greenfield-like, 2 mm below renal" in html_text  # not vacuous: the sentence is there


def test_the_pdf_keeps_its_text_on_the_page_and_apart(tmp_path, pictures):
    """A long title, a long failure, a filter name without spaces and eleven candidates: every piece of text
    and every picture stays within the page, and none overlaps another."""
    many = [candidate(position=f"{i} mm below the renal veins", tilt_deg=1.7 * i) for i in range(10)]
    many[0].figures = dict(pictures)
    many.append(PlanCandidate(filter="a-very-long-filter-name-without-any-spaces-at-all", position="x",
                              state="failed", error="mesh: " + "a long failure message that goes on and on " * 8))
    report = write_plan_report(many, tmp_path, title="IVC filter plan " + "with a very long title " * 6)
    for number, page in enumerate(_pdf_pages(report, _rank(many), tmp_path / "plan_capture.png")):
        renderer = FigureCanvasAgg(page).get_renderer()
        margin, width, height = PDF_MARGIN_IN * page.dpi - 1, page.bbox.width, page.bbox.height  # pixels
        boxes = [t.get_window_extent(renderer) for t in page.findobj(Text) if t.get_text().strip()]
        boxes += [axis.get_window_extent(renderer) for axis in page.axes]
        assert boxes
        for box in boxes:  # within the margins
            assert margin <= box.x0 and box.x1 <= width - margin, (number, box)
            assert margin <= box.y0 and box.y1 <= height - margin, (number, box)
        for i, one in enumerate(boxes):
            for other in boxes[i + 1:]:
                overlap_x = min(one.x1, other.x1) - max(one.x0, other.x0)
                overlap_y = min(one.y1, other.y1) - max(one.y0, other.y0)
                assert overlap_x <= 1 or overlap_y <= 1, (number, one, other)
    assert len(PDF_PAGE.findall((tmp_path / "plan.pdf").read_bytes())) == 1 + 11 + 1


def test_the_pdf_is_the_same_for_the_same_plan(tmp_path, pictures):
    candidates = a_plan(tmp_path, pictures)
    write_plan_report(candidates, tmp_path / "a", title="plan")
    write_plan_report(candidates, tmp_path / "b", title="plan")
    assert (tmp_path / "a" / "plan.pdf").read_bytes() == (tmp_path / "b" / "plan.pdf").read_bytes()
    write_plan_report([failed()], tmp_path / "c", title="plan")
    data = (tmp_path / "c" / "plan.pdf").read_bytes()
    assert len(PDF_PAGE.findall(data)) == 3 and not list(tmp_path.glob("*/.plan.pdf.part"))
