"""The dynamic hold test in the leaderboard and the site: the hold-rate column (— for a run without the
test), a run page's agreement table (ROC AUC with 95% CI per analytic score, force closure vs hold) and
its ROC picture, drawn once (the picture cache: a second build draws nothing), and nothing of it for a
run without agreement.json. Small runs written by the real writers (report.write_table,
benchmark.write_samples_csv, physics.agreement.write_agreement)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from test_report import rec

from graspbench import leaderboard
from graspbench.site import build_site

HOLD = {"enabled": True, "steps": 100}


def _hold_rec(obj: str, i: int, *, held: bool, robustness: float, quality: float, fc: bool = True) -> dict:
    r = rec(obj, i, robustness=robustness, quality=quality, fc=fc, epsilon=quality / 4)
    r.update({"held": held, "hold_tested": True, "hold_position": 0.001, "hold_angle": 0.01,
              "hold_direction": None if held else "+x", "hold_penetration": 1e-5, "hold_failure": ""})
    return r


def _hold_records() -> list[dict]:
    spec = [("apple", True, 0.9, 0.40, True), ("apple", True, 0.7, 0.30, True), ("apple", False, 0.6, 0.35, True),
            ("apple", False, 0.1, 0.05, False), ("cup", True, 0.8, 0.25, True), ("cup", False, 0.3, 0.10, True),
            ("cup", False, 0.0, 0.00, False), ("cup", True, 0.5, 0.20, False)]
    return [_hold_rec(o, i, held=h, robustness=rb, quality=q, fc=fc) for i, (o, h, rb, q, fc) in enumerate(spec)]


def write_runs(root: Path, *, roc: bool = True) -> dict:
    """Two runs of table1-quick: `dcnn` with the hold test and its agreement.json (without its ROC points
    when not `roc`: an agreement.json from before they were recorded), `random` an older table (no hold)."""
    from graspbench.benchmark import write_samples_csv
    from graspbench.physics.agreement import write_agreement
    from graspbench.quality import get_protocol
    from graspbench.report import aggregate, write_table

    protocols = ("simox", "classical", "soft")
    base = {"task": "table1-quick", "samples_per_object": 4, "perturbations": 10, "seed": 0, "protocol": "simox",
            "hand": "armar3_right",
            "protocols": [get_protocol(n, n_perturbations=10).to_dict() for n in protocols]}
    recs = _hold_records()
    t = aggregate(recs, n_boot=20)
    folder = root / "table1-quick" / "dcnn"
    write_table(folder, t, title="t", meta={**base, "method": "dcnn", "hold": HOLD})
    write_samples_csv(folder / "samples.csv", recs, protocols)
    write_agreement(folder, recs, n_boot=50, hand="armar3_right", headline="simox")
    if not roc:
        p = folder / "agreement.json"
        doc = json.loads(p.read_text())
        for r in doc["predictors"]:
            r.pop("roc")
        p.write_text(json.dumps(doc))
    old = [rec("apple", i, robustness=0.2 * i) for i in range(2)] + [rec("cup", i, robustness=0.1) for i in range(2)]
    folder = root / "table1-quick" / "random"
    write_table(folder, aggregate(old, n_boot=20), title="t", meta={**base, "method": "random"})
    write_samples_csv(folder / "samples.csv", old, protocols)
    return t


def test_agreement_json_holds_each_scores_roc_points(tmp_path):
    import numpy as np

    write_runs(tmp_path)
    doc = json.loads((tmp_path / "table1-quick" / "dcnn" / "agreement.json").read_text())
    assert [r["predictor"] for r in doc["predictors"]] == ["simox_force_closure", "simox_quality", "classical_epsilon",
                                                           "soft_epsilon", "robustness", "nominal_force_closure"]
    for r in doc["predictors"]:
        roc = r["roc"]
        assert len(roc["thresholds"]) == len(roc["fpr"]) == len(roc["tpr"]) >= 2
        assert roc["thresholds"][0] is None and (roc["fpr"][0], roc["tpr"][0]) == (0.0, 0.0)
        assert (roc["fpr"][-1], roc["tpr"][-1]) == (1.0, 1.0)
        assert roc["fpr"] == sorted(roc["fpr"]) and roc["tpr"] == sorted(roc["tpr"])
        assert float(np.trapezoid(roc["tpr"], roc["fpr"])) == pytest.approx(r["auc"], abs=1e-5)  # the same AUC


def test_leaderboard_hold_column_for_runs_with_and_without_the_test(tmp_path):
    t = write_runs(tmp_path)
    md, csv_path = leaderboard.rebuild(tmp_path)
    rows = {r["method"]: r for r in csv.DictReader(csv_path.open())}
    assert float(rows["dcnn"]["hold rate"]) == pytest.approx(t["mean"]["hold"])
    assert t["mean"]["hold"] == pytest.approx((2 / 4 + 2 / 4) / 2)  # mean over objects of the per-object rates
    assert rows["random"]["hold rate"] == "" and rows["paper (Schmidt et al. 2018)"]["hold rate"] == ""
    text = md.read_text()
    line = {m: next(x for x in text.splitlines() if f"| {m} |" in x) for m in ("dcnn", "random")}
    head = next(x for x in text.splitlines() if x.startswith("| task |"))
    col = [c.strip() for c in head.split("|")].index("holds")
    assert [c.strip() for c in line["dcnn"].split("|")][col] == "50.0%"
    assert [c.strip() for c in line["random"].split("|")][col] == "—"
    assert leaderboard.hold_rate({"meta": {"hold": {"enabled": False}}, "table": t}) is None


def test_run_page_shows_the_hold_rate_the_auc_table_and_the_roc_picture(tmp_path):
    write_runs(tmp_path / "results")
    site = build_site(tmp_path / "results", tmp_path / "site")
    runs = {r.method: r for r in site.runs}
    assert all(r.problems == [] for r in site.runs), [r.problems for r in site.runs]
    agreement = json.loads((tmp_path / "results" / "table1-quick" / "dcnn" / "agreement.json").read_text())
    page = (site.path.parent / runs["dcnn"].page).read_text()
    assert 'id="hold"' in page and 'id="agreement"' in page and 'id="confusion"' in page
    assert "Hold rate" in page and "50.0%" in page
    for r in agreement["predictors"]:
        assert f">{r['label']}</td>" in page and f'data-v="{r["auc"]!r}"' in page
        assert f"[{r['ci'][0]:.3f}–{r['ci'][1]:.3f}]" in page
    c = agreement["confusion_force_closure_vs_hold"]
    assert f'data-v="{float(c["fc_dropped"])!r}">{c["fc_dropped"]}</td>' in page
    roc = site.path.parent / "runs" / runs["dcnn"].slug / "roc.png"
    assert f'src="{runs["dcnn"].slug}/roc.png"' in page and roc.stat().st_size > 10_000
    assert "<th>holds</th>" in page  # the per-object table's column
    assert (site.path.parent / "runs" / runs["dcnn"].slug / "agreement.json").is_file()

    old = (site.path.parent / runs["random"].page).read_text()  # a run without the test: none of it, no error
    assert 'id="hold"' not in old and 'id="agreement"' not in old and "roc.png" not in old
    assert "<th>holds</th>" not in old and not (site.path.parent / "runs" / runs["random"].slug / "roc.png").exists()

    index = site.path.read_text()
    head = index[index.index('id="leaderboard"'):index.index("</thead>", index.index('id="leaderboard"'))]
    assert "<th>holds</th>" in head
    lb = index[index.index('id="leaderboard"'):index.index("</table>", index.index('id="leaderboard"'))]
    row = {m: next(x for x in lb.split("<tr") if f">{m}</a>" in x) for m in ("dcnn", "random")}
    assert '<td data-v="0.5">50.0%</td>' in row["dcnn"] and '<td data-v="">—</td>' in row["random"]
    assert "None" not in page + old + index


def test_agreement_without_roc_points_shows_the_table_and_says_why_there_is_no_picture(tmp_path):
    write_runs(tmp_path / "results", roc=False)
    site = build_site(tmp_path / "results", tmp_path / "site")
    run = next(r for r in site.runs if r.method == "dcnn")
    page = (site.path.parent / run.page).read_text()
    assert run.problems == [] and 'id="agreement"' in page and "roc.png" not in page
    assert "holds no curve points" in page


def test_a_second_build_draws_no_roc_picture(tmp_path, monkeypatch):
    import graspbench.site as site_mod

    calls = []
    real = site_mod.draw_roc
    monkeypatch.setattr(site_mod, "draw_roc", lambda inputs, out: (calls.append(out), real(inputs, out))[1])
    write_runs(tmp_path / "results")
    out = tmp_path / "site"
    first = build_site(tmp_path / "results", out)
    slug = next(r.slug for r in first.runs if r.method == "dcnn")
    assert calls == [out / "runs" / slug / "roc.png"] and f"runs/{slug}/roc.png" in first.drawn
    calls.clear()
    second = build_site(tmp_path / "results", out)
    assert calls == [] and second.drawn == [] and second.written == [] and f"runs/{slug}/roc.png" in second.reused


def test_an_unreadable_agreement_json_is_a_problem_of_the_run_not_an_error(tmp_path):
    write_runs(tmp_path / "results")
    (tmp_path / "results" / "table1-quick" / "dcnn" / "agreement.json").write_text("{half")
    site = build_site(tmp_path / "results", tmp_path / "site")
    run = next(r for r in site.runs if r.method == "dcnn")
    assert any(p.startswith("agreement.json unreadable") for p in run.problems)
    page = (site.path.parent / run.page).read_text()
    assert 'id="hold"' in page and "No readable agreement.json" in page


def test_hold_pages_fit_1400_px_in_headless_chromium(tmp_path):
    """The index (the leaderboard with its holds column) and the run page with the hold section open
    without errors, broken images or tables wider than a 1,400 px window."""
    from test_site import _browser_or_skip

    _browser_or_skip()
    from graspbench.site_check import check_pages

    write_runs(tmp_path / "results")
    site = build_site(tmp_path / "results", tmp_path / "site")
    run = next(r for r in site.runs if r.method == "dcnn")
    index, page = check_pages([site.path, site.path.parent / run.page], screenshot_dir=tmp_path / "shots")
    assert index.ok, index.problems
    assert page.ok, page.problems
    assert page.images >= 2  # the bar charts and the ROC picture
