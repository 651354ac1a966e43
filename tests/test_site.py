"""The static report site: built from the committed results, broken inputs listed, both force-closure
denominators, robustness curves; and the site opened in headless Chromium (console errors, broken links
and images fail the test; screenshots are saved)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from graspbench import paths
from graspbench.site import build_site, fc_denominators

RESULTS = paths.REPO_ROOT / "results"
HEADER = ("object,sample_index,status,valid,avpp_needed,avpp_distance,z_shift,force_closure,robustness,quality,"
          "epsilon,contacts,perturbation_collisions,object_pixels,seconds,reason\n")


def _row(obj, k, *, status="ok", valid=True, rob=0.0, col=0):
    return f"{obj},{k},{status},{valid},False,0,0,True,{rob:.6g},0.2,0,4,{col},100,0.1,\n"


@pytest.fixture(scope="module")
def committed_site(tmp_path_factory):
    """The site of the committed results, built into a temporary folder."""
    return build_site(RESULTS, tmp_path_factory.mktemp("site"))


@pytest.fixture()
def small_results(tmp_path):
    """A results folder with one good run (a copy of the committed table1-quick/random) and three bad ones."""
    root = tmp_path / "results"
    good = root / "table1-quick" / "random"
    good.mkdir(parents=True)
    for f in ("table1.json", "samples.csv", "examples.png", "provenance.json"):
        shutil.copy(RESULTS / "table1-quick" / "random" / f, good / f)
    (root / "mytask" / "missing").mkdir(parents=True)
    (root / "mytask" / "missing" / "samples.csv").write_text(HEADER)
    (root / "mytask" / "corrupt").mkdir()
    (root / "mytask" / "corrupt" / "table1.json").write_text('{"title": "half a file", "table": {')
    (root / "mytask" / "notatable").mkdir()
    (root / "mytask" / "notatable" / "table1.json").write_text("[1, 2, 3]")
    return root


# ---------------------------------------------------------------------- the site from the committed results
def test_committed_results_build_every_page(committed_site):
    site = committed_site
    assert site.broken == []
    pairs = {(r.task, r.method) for r in site.runs}
    assert pairs >= {(t, m) for t in ("table1", "table1-quick") for m in ("dcnn", "oracle", "centroid", "random")}
    index = site.path.read_text()
    assert index.count('class="paper"') == 2 and "paper (Schmidt et al. 2018)" in index
    assert "<th>objects</th>" in index and '<th rowspan="2" data-col="1">hand</th>' in index
    assert '<th rowspan="2" data-col="3">headline protocol</th>' in index and "None" not in index
    assert 'src="sort.js"' in index and "https://" not in index and "http://" not in index
    for run in site.runs:
        assert run.problems == [], (run.task, run.method, run.problems)
        page = (site.path.parent / run.page).read_text()
        assert f'href="{run.page}"' in index
        for img in ("bars.png", "examples.jpg"):
            assert (site.path.parent / "runs" / run.slug / img).stat().st_size > 10_000
            assert f'src="{run.slug}/{img}"' in page
        if isinstance(run.table.get("protocols"), list):  # a run of the protocol set: every protocol's columns
            for name in run.protocols:
                assert f"<th>{name}: FC, colliding left out</th>" in page
            assert 'id="protocol-values"' in page
            # the paper's Table I (and its footnote) only beside the paper's tasks with the paper's hand
            assert ("definition not given in the paper" in page) == run.beside_paper, run.slug
            assert ("(paper)" in page) == run.beside_paper and ("Table I" in page) == run.beside_paper, run.slug
        else:  # a table from before the protocol set: one protocol, the others said to be missing
            assert "not recorded in this run" in page
        for obj in run.table["objects"]:
            assert f">{obj['object']}</td>" in page


def test_derived_denominator_agrees_with_the_table(committed_site):
    """samples.csv's robustness reproduces table1.json's Average Force Closure for every object, and the
    rate over collision-free copies is never below it."""
    for run in committed_site.runs:
        den = run.denominators
        assert den is not None and den["unrecoverable"] == 0
        for row in run.table["objects"]:
            d = den["objects"][row["object"]]
            assert d["all"] == pytest.approx(row["force_closure"], abs=1e-6)
            assert d["valid"] >= d["all"] - 1e-12


def test_fc_denominators_counts(tmp_path):
    p = tmp_path / "samples.csv"
    p.write_text(HEADER + _row("a", 0, rob=0.5, col=5)  # 5 of 10 FC, 5 collided: 5/5 over the valid ones
                 + _row("a", 1, rob=0.3, col=0)  # 3/10 both ways
                 + _row("a", 2, valid=False, rob=0.9)  # invalid: 0 in both
                 + _row("a", 3, rob=0.0, col=10)  # every copy collided: 0, not 0/0
                 + _row("b", 0, status="failed", valid=False))
    d = fc_denominators(p, 10)
    assert d["objects"]["a"]["all"] == pytest.approx((0.5 + 0.3) / 4)
    assert d["objects"]["a"]["valid"] == pytest.approx((1.0 + 0.3) / 4)
    assert d["objects"]["b"] == {"all": 0.0, "valid": 0.0, "samples": 1}
    assert d["mean"]["valid"] == pytest.approx((1.3 / 4 + 0.0) / 2)
    p.write_text(HEADER + _row("a", 0, rob=0.33, col=0))  # 3.3 of 10 copies: not a count
    bad = fc_denominators(p, 10)
    assert bad["unrecoverable"] == 1 and bad["objects"]["a"]["valid"] is None


# ---------------------------------------------------------------------- bad input
def test_broken_folders_are_listed_and_the_rest_builds(small_results, tmp_path):
    site = build_site(small_results, tmp_path / "site")
    reasons = {b.folder: b.reason for b in site.broken}
    assert set(reasons) == {"mytask/missing", "mytask/corrupt", "mytask/notatable"}
    assert reasons["mytask/missing"] == "table1.json missing"
    assert reasons["mytask/corrupt"].startswith("table1.json unreadable: JSONDecodeError")
    assert "not a table1.json" in reasons["mytask/notatable"]
    index = site.path.read_text()
    for folder in reasons:
        assert f"results/{folder}" in index
    assert [r.method for r in site.runs] == ["random"]
    assert (site.path.parent / site.runs[0].page).is_file()


def test_site_is_the_same_when_rebuilt(small_results, tmp_path):
    a = build_site(small_results, tmp_path / "a")
    b = build_site(small_results, tmp_path / "b")
    files_a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert files_a == files_b and len(files_a) >= 8
    for rel in files_a:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    assert a.path.name == b.path.name == "index.html"


def test_report_command_writes_the_site_and_names_broken_folders(small_results, tmp_path, capsys):
    from graspbench.cli import main

    assert main(["report", "--results", str(small_results), "--out", str(tmp_path / "s")]) == 0
    captured = capsys.readouterr()
    assert "1 runs, 3 broken folders" in captured.out
    assert "broken: results/mytask/corrupt: table1.json unreadable" in captured.err
    assert (tmp_path / "s" / "index.html").is_file()


# ---------------------------------------------------------------------- robustness curves
def test_curve_without_chunks_says_what_to_run_first(tmp_path, monkeypatch, capsys):
    from graspbench.cli import main

    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    shutil.copytree(RESULTS / "table1-quick" / "centroid", tmp_path / "results" / "table1-quick" / "centroid")
    assert main(["robustness-curve", "--task", "table1-quick", "--method", "centroid"]) == 2
    err = capsys.readouterr().err
    assert "no evaluation chunks" in err
    assert "python -m graspbench run --task table1-quick --method centroid" in err and "--recompute" in err


def test_curve_grasps_from_evaluation_chunks(tmp_path, monkeypatch):
    """With chunks under data/, the curve starts from their valid grasps, and only from chunks written
    under the run key recorded in the results' table1.json."""
    from graspbench.robustness_curve import CurveConfig, load_grasps
    from graspbench.tasks import load_task

    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    shutil.copytree(RESULTS / "table1-quick" / "centroid", tmp_path / "results" / "table1-quick" / "centroid")
    key = json.loads((RESULTS / "table1-quick" / "centroid" / "table1.json").read_text())["meta"]["evaluation_key"]
    chunks = tmp_path / "data" / "evaluations" / "table1-quick" / "centroid" / "chunks"
    chunks.mkdir(parents=True)
    eye = [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]

    def record(k, valid):
        return {"object": "apple", "sample_index": k, "status": "ok", "valid": valid, "robustness": 0.5,
                "T_cam_obj": eye, "T_cam_gcp": eye}

    (chunks / "apple-0000.json").write_text(json.dumps(
        {"key": key, "object": "apple", "start": 0, "stop": 3,
         "records": [record(0, True), record(1, False), record(2, True)]}))
    (chunks / "apple-0008.json").write_text(json.dumps(
        {"key": "another-run", "object": "apple", "start": 8, "stop": 9, "records": [record(8, True)]}))
    (chunks / "apple-0016.json").write_text("{ half a chunk")
    src = load_grasps(load_task("table1-quick"), "centroid", CurveConfig(objects=("apple",), samples_per_object=5))
    assert src.kind == "chunks"
    assert [g.sample_index for g in src.grasps] == [0, 2]
    assert src.grasps[0].T_obj_gcp.shape == (4, 4) and src.grasps[0].table_robustness == 0.5


def test_curve_on_recomputed_grasps(tmp_path, monkeypatch):
    """A tiny curve (1 object, 1 grasp, 2 scales, 4 copies) on re-executed grasps: checked against
    samples.csv, counts per scale, the same numbers again from the same seed, and the site plots it."""
    from graspbench.robustness_curve import CurveConfig, read_curve, run_curve
    from graspbench.tasks import load_task

    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    shutil.copytree(RESULTS / "table1-quick" / "centroid", tmp_path / "results" / "table1-quick" / "centroid")
    task = load_task("table1-quick")
    cfg = CurveConfig(objects=("apple",), samples_per_object=1, perturbations=4, scales=(0.5, 2.0), bootstrap=50)
    curve, files = run_curve(task, "centroid", cfg, recompute=True)
    assert curve["source"] == "recompute" and curve["checked_against_samples_csv"] >= 1 and curve["mismatches"] == []
    assert curve["size"]["grasps"] == 1 and [p["scale"] for p in curve["points"]] == [0.5, 2.0]
    g = curve["grasps"][0]
    assert g["n_tested"] == [4, 4] and all(0 <= f <= 4 - c for f, c in zip(g["n_force_closure"], g["n_collision"]))
    assert curve["points"][1]["pos_bound_mm"] == pytest.approx(20.0)
    assert read_curve(files["json"])["points"] == json.loads(json.dumps(curve["points"]))
    assert files["png"].stat().st_size > 5_000
    again, _ = run_curve(task, "centroid", cfg, recompute=True)
    assert again["grasps"] == curve["grasps"]
    site = build_site(tmp_path / "results", tmp_path / "site")
    assert site.runs[0].curve is not None
    assert (tmp_path / "site" / "curves-table1-quick.png").is_file()
    assert 'src="curves-table1-quick.png"' in site.path.read_text()


# ---------------------------------------------------------------------- in a real browser
def _browser_or_skip():
    from graspbench.site_check import find_chromium

    if find_chromium() is None:
        pytest.skip("no Chromium executable found (GRASPBENCH_CHROMIUM, /usr/bin/chromium, PATH); "
                    "install Debian's `chromium` package (.ci/run does)")


def test_site_in_headless_chromium(committed_site, tmp_path):
    """The index and one method page open without console errors, failed requests, broken images or
    links; clicking a header sorts the leaderboard. Screenshots: tmp, and GRASPBENCH_SCREENSHOTS if set."""
    _browser_or_skip()
    from graspbench.site_check import check_pages, check_site

    shots = Path(os.environ.get("GRASPBENCH_SCREENSHOTS") or tmp_path / "shots")
    reports = check_site(committed_site, shots)
    assert len(reports) == 2
    for rep in reports:
        assert rep.ok, rep.problems
        assert rep.screenshot is not None and rep.screenshot.stat().st_size > 20_000
    index, page = reports
    assert index.links >= 8 and page.images >= 2

    seen = {}

    def sort_by_force_closure(pg, path):
        col = [c.strip() for c in pg.eval_on_selector_all("#leaderboard thead th", "hs => hs.map(h => h.textContent)")]
        i = next(k for k, h in enumerate(col) if h.startswith("avg force closure"))
        pg.click(f"#leaderboard thead th:nth-child({i + 1})")  # ascending
        seen["up"] = pg.eval_on_selector_all(f"#leaderboard tbody td:nth-child({i + 1})",
                                             "cs => cs.map(c => c.getAttribute('data-v'))")
        pg.click(f"#leaderboard thead th:nth-child({i + 1})")  # descending
        seen["down"] = pg.eval_on_selector_all(f"#leaderboard tbody td:nth-child({i + 1})",
                                               "cs => cs.map(c => c.getAttribute('data-v'))")

    (rep,) = check_pages([committed_site.path], actions=sort_by_force_closure)
    assert rep.ok, rep.problems
    up = [float(v) for v in seen["up"]]
    assert up == sorted(up) and len(up) == len(committed_site.runs) + 2  # + the paper's row of each paper task
    assert [float(v) for v in seen["down"]] == sorted(up, reverse=True)


def test_browser_check_catches_broken_pages(tmp_path):
    """The check can fail: a missing image, a dead link, a missing anchor, an off-line link and a
    console error are each reported."""
    _browser_or_skip()
    from graspbench.site_check import check_pages

    (tmp_path / "ok.html").write_text('<!DOCTYPE html><html><head><link rel="icon" href="data:,"></head>'
                                      '<body id="top">fine</body></html>')
    (tmp_path / "bad.html").write_text(
        '<!DOCTYPE html><html><head><link rel="icon" href="data:,"><title>bad</title></head><body>'
        '<img src="missing.png"><a href="nope.html">dead</a><a href="ok.html#nowhere">anchor</a>'
        '<a href="ok.html#top">fine</a><a href="https://example.org/">away</a>'
        '<script>console.error("deliberate")</script></body></html>')
    good, bad = check_pages([tmp_path / "ok.html", tmp_path / "bad.html"])
    assert good.ok, good.problems
    assert bad.broken_images == ["missing.png"]
    assert any("missing.png" in f for f in bad.failed_requests)
    assert "deliberate" in bad.console_errors
    assert len(bad.broken_links) == 3
    assert any("nope.html (no such file)" in b for b in bad.broken_links)
    assert any("no element with id 'nowhere'" in b for b in bad.broken_links)
    assert any("example.org" in b and "network" in b for b in bad.broken_links)


def test_no_results_folder_gives_an_empty_site(tmp_path):
    site = build_site(tmp_path / "no-such-results", tmp_path / "site")
    assert site.runs == [] and site.broken == []
    assert "No robustness_curve.json" in site.path.read_text()


def test_a_run_of_the_protocol_set_shows_every_protocol_side_by_side(tmp_path):
    """A table1.json with the protocol set: the run page and the index show each protocol's numbers
    (both denominators, quality) from the table, its recorded values, and the paper's mark."""
    from test_report import rec

    from graspbench.benchmark import write_samples_csv
    from graspbench.quality import get_protocol
    from graspbench.report import aggregate, write_table

    recs = [rec("apple", 0, robustness=0.4, robustness_valid=0.8, soft=(True, 0.9, 0.02)),
            rec("apple", 1, robustness=0.6, soft=(True, 0.7, 0.04)),
            rec("cup", 0, robustness=0.2, robustness_valid=0.25, soft=(True, 0.3, 0.01))]
    t = aggregate(recs, n_boot=20)
    meta = {"task": "table1-quick", "method": "dcnn", "samples_per_object": 2, "perturbations": 10, "seed": 0,
            "protocol": "simox", "protocols": [get_protocol(n, n_perturbations=10).to_dict()
                                               for n in ("simox", "classical", "soft")]}
    folder = tmp_path / "results" / "table1-quick" / "dcnn"
    write_table(folder, t, title="t", meta=meta)
    write_samples_csv(folder / "samples.csv", recs, ("simox", "classical", "soft"))
    site = build_site(tmp_path / "results", tmp_path / "site")
    (run,) = site.runs
    assert run.problems == [] and run.protocols == ["simox", "classical", "soft"]
    page = (site.path.parent / run.page).read_text()
    soft = t["mean"]["protocols"]["soft"]
    assert soft["force_closure"] == pytest.approx(((0.9 + 0.7) / 2 + 0.3) / 2)
    assert f'data-v="{soft["force_closure"]!r}"' in page and f'data-v="{soft["force_closure_valid"]!r}"' in page
    assert f'data-v="{t["mean"]["force_closure_valid"]!r}"' in page  # the headline's left-out denominator
    assert "<code>soft</code>" in page and 'id="protocol-values"' in page and "patch_radius" in page
    assert "definition not given in the paper" in page
    index = site.path.read_text()
    protocols = index[index.index('<table class="sortable" id="protocols"'):index.index('id="curves"')]
    assert "not recorded in this run" not in protocols
    assert f'data-v="{soft["quality"]!r}"' in protocols


# ---------------------------------------------------------------------- incremental rebuilds
def _two_runs(root: Path) -> None:
    for m in ("random", "centroid"):
        d = root / "table1-quick" / m
        d.mkdir(parents=True)
        for f in ("table1.json", "samples.csv", "examples.png"):
            shutil.copy(RESULTS / "table1-quick" / m / f, d / f)


def test_a_rebuild_draws_only_the_pictures_whose_inputs_changed(tmp_path, monkeypatch):
    """A second build of unchanged results draws nothing and writes no file (mtimes kept); changing one
    run's table1.json redraws that run's bar charts only and rewrites only its files and the index;
    a picture overwritten behind the site's back is drawn again; keys do not depend on the location."""
    import graspbench.site as site_mod

    calls = []
    real = site_mod.draw_bars
    monkeypatch.setattr(site_mod, "draw_bars", lambda inputs, out: (calls.append(out), real(inputs, out))[1])
    root, out = tmp_path / "results", tmp_path / "site"
    _two_runs(root)
    first = build_site(root, out)
    slugs = {r.method: r.slug for r in first.runs}
    assert len(calls) == 2 and sorted(first.drawn) == sorted(
        f"runs/{s}/{f}" for s in slugs.values() for f in ("bars.png", "examples.jpg"))
    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}

    calls.clear()
    second = build_site(root, out)
    assert calls == [] and second.drawn == [] and second.written == [] and len(second.reused) == 4
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == mtimes

    p = root / "table1-quick" / "random" / "table1.json"
    doc = json.loads(p.read_text())
    doc["table"]["objects"][0]["valid"] = 0.25
    p.write_text(json.dumps(doc))
    third = build_site(root, out)
    assert calls == [out / "runs" / slugs["random"] / "bars.png"]
    assert third.drawn == [f"runs/{slugs['random']}/bars.png"]
    allowed = {out / "runs" / slugs["random"] / "table1.json", out / "runs" / slugs["random"] / "bars.png",
               out / f"runs/{slugs['random']}.html", out / "index.html", out / "pictures.json"}
    assert set(third.written) <= allowed and out / "runs" / slugs["random"] / "bars.png" in third.written
    assert all(p.stat().st_mtime_ns == mtimes[p] for p in mtimes if p not in allowed)

    (out / "runs" / slugs["centroid"] / "bars.png").write_bytes(b"not the picture")
    assert build_site(root, out).drawn == [f"runs/{slugs['centroid']}/bars.png"]

    shutil.copytree(root, tmp_path / "elsewhere")  # the same results at another path: the same keys
    build_site(tmp_path / "elsewhere", tmp_path / "site2")
    assert (tmp_path / "site2" / "pictures.json").read_text() == (out / "pictures.json").read_text()

    shutil.rmtree(root / "table1-quick" / "centroid")  # a run that is gone leaves nothing behind
    build_site(root, out)
    assert not (out / "runs" / slugs["centroid"]).exists() and not (out / f"runs/{slugs['centroid']}.html").exists()

    # the reference: a build from scratch of the same results gives the same files, byte for byte
    build_site(root, tmp_path / "fresh")
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "fresh") for p in (tmp_path / "fresh").rglob("*") if p.is_file())
    for rel in files:
        assert (out / rel).read_bytes() == (tmp_path / "fresh" / rel).read_bytes(), rel


def test_the_plotting_codes_version_is_part_of_the_key(tmp_path, monkeypatch):
    import graspbench.site_plots as plots

    root, out = tmp_path / "results", tmp_path / "site"
    _two_runs(root)
    build_site(root, out)
    monkeypatch.setattr(plots, "picture_code_version", lambda: "another version")
    assert len(build_site(root, out).drawn) == 4


# ---------------------------------------------------------------------- layout
def test_an_interrupted_run_is_listed_as_incomplete_not_broken(small_results, tmp_path):
    run = small_results / "mytask" / "interrupted"
    run.mkdir()
    (run / ".lock").write_text("123\n")
    site = build_site(small_results, tmp_path / "site")
    assert [b.folder for b in site.incomplete] == ["mytask/interrupted"]
    assert "mytask/interrupted" not in {b.folder for b in site.broken}
    assert "incomplete" in site.incomplete[0].reason
    index = site.path.read_text()
    assert 'id="incomplete"' in index and '<tr class="incomplete"><td class="l"><code>results/mytask/interrupted' in index


def test_python_none_is_never_printed(small_results, tmp_path):
    p = small_results / "table1-quick" / "random" / "table1.json"
    doc = json.loads(p.read_text())
    doc["meta"].update(date=None, commit=None, seed=None, samples_per_object=None, predict_batch_error=None)
    p.write_text(json.dumps(doc))
    site = build_site(small_results, tmp_path / "site")
    for page in [site.path, site.path.parent / site.runs[0].page]:
        text = page.read_text()
        assert "None" not in text, page
    assert "<dt>date</dt><dd>—</dd>" in (site.path.parent / site.runs[0].page).read_text()


def test_method_colours_are_stable_and_legends_sit_outside_the_data(monkeypatch, tmp_path):
    """A method's colour does not depend on which other methods are plotted (nor on PYTHONHASHSEED: a
    CRC-32, pinned here), and no legend overlaps an axes' data area."""
    import graspbench.viz as viz
    from graspbench.robustness_curve import plot_curves
    from graspbench.site_plots import bars_inputs, draw_bars

    assert viz.method_colour("dcnn") == "#1f77b4" and viz.method_colour("oracle") == "#2ca02c"
    assert viz.method_colour("mygrasp") == viz.PALETTE[0xAC069706 % len(viz.PALETTE)] == viz.method_colour("mygrasp")
    figs = []
    real_save = viz.save_figure

    def keep(fig, path, **kw):
        fig.canvas.draw()
        figs.append(fig)
        return real_save(fig, path, **kw)

    monkeypatch.setattr(viz, "save_figure", keep)
    curve = json.loads((RESULTS / "table1-quick" / "dcnn" / "robustness_curve.json").read_text())
    others = [dict(curve, method=m) for m in ("zeta", "alpha")]
    plot_curves([curve] + others[:1], tmp_path / "a.png")
    plot_curves(others[::-1] + [curve], tmp_path / "b.png")
    doc = json.loads((RESULTS / "table1-quick" / "dcnn" / "table1.json").read_text())
    draw_bars(bars_inputs(doc["table"], title="t", with_paper=True), tmp_path / "bars.png")

    def colours(fig):
        return {ln.get_label(): ln.get_color() for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")}

    a, b, bars = figs
    assert colours(a)["dcnn"] == colours(b)["dcnn"] == viz.method_colour("dcnn")
    assert colours(a)["zeta"] == colours(b)["zeta"] == viz.method_colour("zeta")
    for fig in figs:
        legends = [lg for ax in fig.axes for lg in [ax.get_legend()] if lg] + list(fig.legends)
        assert legends
        for lg in legends:
            box = lg.get_window_extent()
            for ax in fig.axes:
                assert not box.overlaps(ax.get_window_extent()), "a legend covers an axes"


def test_browser_check_catches_a_table_wider_than_the_window(tmp_path):
    _browser_or_skip()
    from graspbench.site_check import check_pages

    cells = "".join(f"<td>column {i} with a long value</td>" for i in range(40))
    (tmp_path / "wide.html").write_text('<!DOCTYPE html><html><head><link rel="icon" href="data:,"></head><body>'
                                        f'<div class="wide" style="overflow-x:auto"><table id="t"><tr>{cells}</tr>'
                                        "</table></div></body></html>")
    (rep,) = check_pages([tmp_path / "wide.html"])
    assert rep.overflowing and rep.overflowing[0].startswith("table t by") and not rep.ok
