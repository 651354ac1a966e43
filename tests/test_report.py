"""Table I from records: exact means, bootstrap CIs, the written md/csv/json, the leaderboard, pictures."""

from __future__ import annotations

import csv
import json
import math
import warnings

import numpy as np
import pytest

from graspbench import leaderboard
from graspbench.example_grasps import draw_examples, pick_examples
from graspbench.report import (COLUMNS, PAPER_MEAN, PAPER_TABLE1, RecordFormatError, aggregate, markdown,
                               read_csv_table, write_table)


def _pose(z: float = 0.42, x: float = 0.0) -> list:
    T = np.eye(4)
    T[:3, 3] = [x, 0.0, z]
    return T.tolist()


def rec(obj: str, i: int, *, valid=True, robustness=0.5, quality=0.2, avpp=False, dist=0.0, fc=True,
        epsilon=0.05, status="ok", robustness_valid=None, soft=None) -> dict:
    """A record as the runner writes it: the flat (headline simox) scores and every protocol's; the
    classical protocol's quality is `epsilon`; `soft`: the soft protocol's (fc, robustness, quality)."""
    rv = robustness if robustness_valid is None else robustness_valid
    sfc, srob, sq = soft if soft is not None else (fc, robustness, epsilon)
    per = {"simox": {"force_closure": fc, "quality": quality, "robustness": robustness, "robustness_valid": rv},
           "classical": {"force_closure": fc, "quality": epsilon, "robustness": robustness, "robustness_valid": rv},
           "soft": {"force_closure": sfc, "quality": sq, "robustness": srob, "robustness_valid": srob}}
    return {"object": obj, "sample_index": i, "status": status, "reason": "" if status == "ok" else "boom",
            "valid": valid, "avpp_needed": avpp, "avpp_distance": dist, "avpp_freed": avpp, "z_shift": 0.0,
            "force_closure": fc, "quality": quality, "epsilon": epsilon, "robustness": robustness,
            "robustness_valid": rv, "contacts": 4, "protocol": "simox", "protocols": per,
            "T_cam_obj": _pose(0.42), "T_cam_pred": _pose(0.40, 0.01), "T_cam_gcp": _pose(0.38, 0.01), "seconds": 0.1}


def four_bleach() -> list[dict]:
    return [
        rec("bleach", 0, robustness=1.0, quality=0.4, avpp=True, dist=0.010, epsilon=0.1),
        rec("bleach", 1, robustness=0.5, quality=0.2, avpp=True, dist=0.030, epsilon=0.05),
        rec("bleach", 2, valid=False, robustness=0.9, quality=0.3, fc=True),  # invalid: scores forced to 0
        rec("bleach", 3, status="failed", valid=False, robustness=0.0, quality=0.0, fc=False, epsilon=0.0),
    ]


def test_paper_table_copied():
    assert len(PAPER_TABLE1) == 19
    assert PAPER_TABLE1["bleach"] == {"valid": 0.96, "force_closure": 0.84, "quality": 0.32, "avpp": 0.18}
    assert PAPER_TABLE1["cheerios"] == {"valid": 0.66, "force_closure": 0.12, "quality": 0.04, "avpp": 0.89}
    assert PAPER_TABLE1["hammer7"]["avpp"] == pytest.approx(0.78)
    fc = [v["force_closure"] for v in PAPER_TABLE1.values()]
    assert PAPER_MEAN["force_closure"] == pytest.approx(sum(fc) / 19)
    assert PAPER_MEAN["valid"] == pytest.approx(16.87 / 19)  # the paper's valid column sums to 1687%
    assert PAPER_MEAN["force_closure"] == pytest.approx(10.49 / 19)
    assert [c.key for c in COLUMNS][:4] == ["valid", "force_closure", "quality", "avpp"]


def test_aggregate_exact_means():
    t = aggregate(four_bleach(), n_boot=200)
    (row,) = t["objects"]
    assert row["object"] == "bleach" and row["samples"] == 4 and row["failures"] == 1
    assert row["valid"] == pytest.approx(0.5)
    assert row["force_closure"] == pytest.approx((1.0 + 0.5) / 4)  # invalid and failed count 0
    assert row["quality"] == pytest.approx(0.6 / 4)
    assert row["avpp"] == pytest.approx(0.5)
    assert row["nominal_force_closure"] == pytest.approx(0.5)
    assert row["epsilon"] == pytest.approx(0.15 / 4)
    assert row["avpp_distance_mm"] == pytest.approx(20.0)
    for k in ("valid", "force_closure", "quality", "avpp", "nominal_force_closure", "epsilon"):
        lo, hi = row[f"{k}_ci"]
        assert lo <= row[k] <= hi
        assert isinstance(row[k], float) and isinstance(lo, float)
    for k in ("valid", "force_closure", "avpp", "nominal_force_closure"):
        assert 0.0 <= row[f"{k}_ci"][0] <= row[f"{k}_ci"][1] <= 1.0
    assert t["mean"]["force_closure"] == pytest.approx(row["force_closure"])
    assert t["paper"]["objects"] == {"bleach": PAPER_TABLE1["bleach"]}
    json.dumps(t, allow_nan=False)  # plain JSON, no NaN


def test_aggregate_mean_row_objects_order_and_determinism():
    recs = [rec("apple", i, robustness=r) for i, r in enumerate([0.2, 0.4, 0.6, 0.8] * 3 + [0.1, 0.9])]
    recs += [rec("cup", i, robustness=1.0, avpp=False) for i in range(3)]
    t = aggregate(recs, seed=3, n_boot=300, objects=["cup", "apple", "salt"])
    assert [r["object"] for r in t["objects"]] == ["cup", "apple", "salt"]
    salt = t["objects"][2]
    assert salt["samples"] == 0 and salt["valid"] is None
    m = t["mean"]
    assert m["samples"] == 17
    assert m["force_closure"] == pytest.approx((1.0 + 0.5) / 2)  # objects weigh equally
    assert m["force_closure_ci"][0] <= 0.75 <= m["force_closure_ci"][1]
    assert m["avpp_distance_mm"] is None
    assert t["objects"][0]["force_closure_ci"] == [1.0, 1.0]  # no spread, no interval
    assert aggregate(recs, seed=3, n_boot=300, objects=["cup", "apple", "salt"]) == t
    other = aggregate(recs, seed=4, n_boot=300, objects=["cup", "apple", "salt"])
    assert other["objects"][1]["force_closure_ci"] != t["objects"][1]["force_closure_ci"]
    # an object's CI does not depend on the other objects in the table
    alone = aggregate([r for r in recs if r["object"] == "apple"], seed=3, n_boot=300)
    assert alone["objects"][0]["force_closure_ci"] == t["objects"][1]["force_closure_ci"]
    assert t["paper"]["mean"]["valid"] == pytest.approx((1.00 + 1.00 + 0.94) / 3)


def test_all_invalid_scores_zero():
    recs = [rec("salt", i, valid=False, robustness=0.9, quality=0.3, epsilon=0.2) for i in range(5)]
    row = aggregate(recs, n_boot=50)["objects"][0]
    assert row["valid"] == 0.0 and row["force_closure"] == 0.0 and row["quality"] == 0.0
    assert row["epsilon"] == 0.0 and row["nominal_force_closure"] == 0.0
    assert row["force_closure_ci"] == [0.0, 0.0]


def _meta(**extra) -> dict:
    from graspbench.quality import get_protocol

    return {"task": "table1-quick", "method": "oracle", "samples_per_object": 4, "perturbations": 300,
            "seed": 0, "commit": "abc123", "command": "python -m graspbench run", "seconds": 12.5, "date": "2024-01-01",
            "protocol": "simox", "protocols": [get_protocol(n).to_dict() for n in ("simox", "classical", "soft")],
            **extra}


def test_write_table(tmp_path):
    t = aggregate(four_bleach() + [rec("mystery", 0)], n_boot=100)
    paths = write_table(tmp_path, t, title="Table I (test)", meta=_meta())
    assert set(paths) == {"json", "csv", "md"}
    doc = json.loads(paths["json"].read_text())
    assert doc["meta"]["method"] == "oracle" and doc["table"]["objects"][0]["object"] == "bleach"
    assert doc["table"]["protocols"] == ["simox", "classical", "soft"]
    assert [p["name"] for p in doc["meta"]["protocols"]] == ["simox", "classical", "soft"]
    rows = read_csv_table(paths["csv"])
    assert [r["object"] for r in rows] == ["bleach", "mystery", "mean"]
    assert float(rows[0]["force_closure"]) == pytest.approx(0.375)
    assert float(rows[0]["soft:force_closure_valid"]) == pytest.approx(0.375)
    assert float(rows[0]["paper_valid"]) == pytest.approx(0.96)
    assert rows[1]["paper_valid"] == ""
    assert float(rows[2]["valid"]) == pytest.approx((0.5 + 1.0) / 2)
    assert "force_closure_lo" in rows[0] and "avpp_hi" in rows[0] and "classical:quality_hi" in rows[0]
    head = paths["csv"].read_text().splitlines()[0]
    assert head.startswith("object,samples,failures,valid,valid_lo,")  # plain CSV: the header first
    assert doc["csv"]["headline_protocol"] == "simox" and doc["csv"]["protocols"] == ["simox", "classical", "soft"]
    assert doc["meta"]["protocols"][2]["contact_model"] == "soft"  # the values live in the JSON
    md = paths["md"].read_text()
    assert md.startswith("# Table I (test)")
    assert "| bleach | 50% (96%) | 38% (84%) | 38% (84%) | 0.15 (0.32) | 50% (18%) |" in md
    assert "| mystery | 100% (–) |" in md
    assert "**mean**" in md and "20.0 mm" in md
    assert "300 slightly displaced copies" in md
    assert "- task: table1-quick" in md and "`abc123`" in md
    assert "95% confidence intervals" in md
    assert "definition not given in the paper" in md
    assert "## Protocol `classical`" in md and "## Protocol `soft`" in md
    assert "| contact_model | `hard` | `hard` | `soft` |" in md  # the protocols' values as a table


def test_protocols_side_by_side_and_both_denominators():
    """Per protocol, both denominators from the records' own numbers; invalid samples are 0 under every
    protocol; the soft protocol's numbers are its own, not the headline's."""
    recs = [rec("apple", 0, robustness=0.4, robustness_valid=0.8, fc=False, soft=(True, 0.9, 0.02)),
            rec("apple", 1, robustness=0.6, robustness_valid=0.6, fc=True, soft=(True, 1.0, 0.04)),
            rec("apple", 2, valid=False, robustness=0.9, soft=(True, 1.0, 0.5))]
    t = aggregate(recs, n_boot=50)
    row = t["objects"][0]
    assert t["protocols"] == ["simox", "classical", "soft"]
    assert row["force_closure"] == pytest.approx(1.0 / 3) and row["force_closure_valid"] == pytest.approx(1.4 / 3)
    simox, soft = row["protocols"]["simox"], row["protocols"]["soft"]
    assert simox["force_closure"] == pytest.approx(row["force_closure"])
    assert simox["force_closure_valid"] == pytest.approx(1.4 / 3)
    assert simox["nominal_force_closure"] == pytest.approx(1 / 3)
    assert soft["force_closure"] == pytest.approx(1.9 / 3) and soft["nominal_force_closure"] == pytest.approx(2 / 3)
    assert soft["quality"] == pytest.approx(0.06 / 3)  # the invalid sample's 0.5 does not count
    for v in (simox, soft):
        for k in ("force_closure", "force_closure_valid", "quality"):
            lo, hi = v[f"{k}_ci"]
            assert lo <= v[k] <= hi
    assert t["mean"]["protocols"]["soft"]["force_closure"] == pytest.approx(soft["force_closure"])
    json.dumps(t, allow_nan=False)
    only = aggregate(recs, n_boot=50, protocols=("soft",))  # a subset, in the order given
    assert list(only["objects"][0]["protocols"]) == ["soft"]


def test_records_of_an_older_evaluation_are_a_clear_error():
    old = {k: v for k, v in rec("cup", 7).items() if k != "protocols"}
    with pytest.raises(RecordFormatError, match=r"cup #7: no per-protocol scores.*re-run the evaluation"):
        aggregate([rec("cup", 0), old], n_boot=10)
    with pytest.raises(RecordFormatError, match="no scores for protocol 'nosuch'"):
        aggregate([rec("cup", 0)], n_boot=10, protocols=("simox", "nosuch"))


def test_an_older_table_still_renders_its_one_protocol(tmp_path):
    """table1.json from before the protocol set (no "protocols", no left-out denominator): the Markdown,
    the leaderboard and the CSV show its one protocol and say what is not recorded."""
    t = aggregate([rec("apple", i) for i in range(3)], n_boot=20)
    for row in t["objects"] + [t["mean"]]:
        row.pop("protocols")
        row.pop("force_closure_valid")
        row.pop("force_closure_valid_ci")
    t.pop("protocols")
    meta = _meta(task="table1-quick", method="dcnn")
    meta.pop("protocols")
    md = markdown(t, title="old", meta=meta)
    assert "not recorded" in md and "Protocol values not recorded in this run" in md
    write_table(tmp_path / "table1-quick" / "dcnn", t, title="old", meta=meta)
    rows = leaderboard.collect(tmp_path)
    (dcnn,) = [r for r in rows if r["method"] == "dcnn"]
    assert dcnn["protocol"] == "simox" and dcnn["avg force closure (colliding left out)"] is None
    text = leaderboard.markdown(rows)
    assert "not recorded" in text


def _write_result(root, task, method, fc, **meta_extra):
    t = aggregate([rec("apple", i, robustness=fc) for i in range(3)], n_boot=20)
    meta = {"task": task, "method": method, "samples_per_object": 3, "perturbations": 50, "commit": "c0ffee",
            "date": "2024-05-01", **meta_extra}
    write_table(root / task / method, t, title="t", meta=meta)
    return t


def test_leaderboard_rebuild(tmp_path):
    _write_result(tmp_path, "table1-quick", "random", 0.1)
    _write_result(tmp_path, "table1-quick", "dcnn", 0.6)
    _write_result(tmp_path, "other", "dcnn", 0.3)
    (tmp_path / "table1-quick" / "broken").mkdir()
    (tmp_path / "table1-quick" / "broken" / "table1.json").write_text("{not json")
    (tmp_path / "benchmarks" / "x").mkdir(parents=True)
    (tmp_path / "benchmarks" / "x" / "table1.json").write_text("{}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        md, csv_path = leaderboard.rebuild(tmp_path)
    msgs = [str(w.message) for w in caught]
    assert any("broken/table1.json" in m for m in msgs)
    assert not any("benchmarks" in m for m in msgs)
    rows = list(csv.DictReader(csv_path.open()))
    assert [(r["task"], r["method"]) for r in rows] == [
        ("other", "dcnn"), ("table1-quick", "dcnn"), ("table1-quick", "paper (Schmidt et al. 2018)"),
        ("table1-quick", "random")]  # paper mean FC 55.2%: between the two
    assert float(rows[1]["avg force closure"]) == pytest.approx(0.6)
    assert rows[1]["samples/object"] == "3" and rows[1]["commit"] == "c0ffee"
    assert rows[1]["protocol"] == "simox" and rows[1]["protocols"] == "simox classical soft"
    assert float(rows[1]["soft: avg force closure (colliding left out)"]) == pytest.approx(0.6)
    assert float(rows[1]["classical: quality"]) == pytest.approx(0.05)
    assert rows[2]["classical: quality"] == ""  # the paper has no classical protocol
    text = md.read_text()
    assert "python -m graspbench leaderboard" in text
    assert f"{100 * PAPER_MEAN['force_closure']:.1f}% †" in text and "definition not given in the paper" in text
    assert "## Protocols side by side" in text and "soft: avg FC (failures / left out)" in text
    first = text
    with pytest.warns(UserWarning, match="broken"):
        leaderboard.rebuild(tmp_path)
    assert md.read_text() == first  # deterministic


def test_cli_leaderboard(tmp_path, capsys):
    from graspbench.cli import main

    _write_result(tmp_path, "table1", "oracle", 0.9)
    assert main(["leaderboard", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| table1 | armar3_right | oracle |" in out and "paper (Schmidt et al. 2018)" in out


def test_pick_examples_prefers_valid_with_avpp():
    recs = [rec("cup", 0, valid=False), rec("cup", 1), rec("cup", 2, avpp=True, dist=0.01), rec("cup", 3, avpp=True),
            rec("apple", 5, status="failed", valid=False)]
    picks = pick_examples(recs)
    assert [(r["object"], r["sample_index"]) for r in picks] == [("cup", 2), ("apple", 5)]


def test_draw_examples_png(tmp_path):
    from graspbench.render import PinholeCamera

    cam = PinholeCamera(200, 200, math.radians(55))
    depth = np.zeros((200, 200), np.float32)
    depth[60:140, 70:130] = 0.42
    recs = [rec("cup", 0, avpp=True, dist=0.02), rec("apple", 0, valid=False), rec("salt", 0, status="failed")]
    recs[2]["T_cam_pred"] = (np.full((4, 4), np.nan)).tolist()  # failed method: nothing to draw, no crash
    calls = []

    def depth_of(r):
        calls.append(r["object"])
        return depth

    def scene(r):
        if r["object"] == "apple":
            raise RuntimeError("no GL")
        return np.zeros((32, 32, 3), np.uint8)

    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        out = draw_examples(recs, tmp_path / "ex.png", camera=cam, depth_of=depth_of, scene_image_of=scene)
    assert calls == ["cup", "apple", "salt"]
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_scene_picture_of_a_record():
    from graspbench.example_grasps import scene_image_from_record

    r = rec("apple", 0)
    r["T_cam_gcp"] = _pose(0.42 - 0.12)  # 12 cm in front of the object's origin, approaching it along +z
    img = scene_image_from_record("armar3_right", size=64)(r)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert img.reshape(-1, 3).std(axis=0).max() > 5  # something was drawn, not a blank frame


#: A recorded grasp (table1@shadow_hand_right, oracle, softball #0, 2026-12-25) whose side view had the
#: camera inside the Shadow hand's forearm: T_obj_gcp (4, 4) m, object frame, and the closed joints (rad).
SHADOW_SOFTBALL_GCP = [[0.884561, -0.415626, -0.211677, -0.042458], [-0.221471, 0.025137, -0.974843, 0.006139],
                       [0.410491, 0.909188, -0.069814, 0.088749], [0.0, 0.0, 0.0, 1.0]]
SHADOW_SOFTBALL_Q = [0.62, 0.62, 0.64, 0.66, 0.64, 0.64, 0.62, 0.6, 0.62, 0.62, 0.62]


def _grasp_scene(hand_name, object_name, T, q):
    from graspbench.hands import load_hand
    from graspbench.objects import load_object
    from graspbench.sim.scene import HandScene

    hand, asset = load_hand(hand_name), load_object(object_name)
    scene = HandScene(hand, asset.mjcf_model(), visual=True)
    scene.set_gcp_pose(np.asarray(T, dtype=np.float64))
    scene.set_joints(np.asarray(q, dtype=np.float64) if q is not None else hand.open_q)
    scene.forward()
    return hand, asset, scene


def test_grasp_view_moves_the_camera_out_of_a_hand_that_hides_the_object():
    from graspbench.viz import GRASP_VIEWS, VISIBLE_ENOUGH, grasp_view, visible_share

    hand, asset, scene = _grasp_scene("shadow_hand_right", "softball", SHADOW_SOFTBALL_GCP, SHADOW_SOFTBALL_Q)
    bodies = scene.model.geom_bodyid[scene.object_geoms]
    view = grasp_view(scene.model, scene.data, bodies, SHADOW_SOFTBALL_GCP, hand.approach_axis, asset.bounds)
    side = np.cross(np.asarray(SHADOW_SOFTBALL_GCP)[:3, :3] @ hand.approach_axis, [0.0, 0.0, 1.0])
    first = dict(view, azimuth=float(np.degrees(np.arctan2(side[1], side[0]))) + GRASP_VIEWS[0][0],
                 elevation=GRASP_VIEWS[0][1])  # the side view every picture used before
    assert visible_share(scene.model, scene.data, bodies, first, asset.bounds) < VISIBLE_ENOUGH  # the forearm
    assert (view["azimuth"], view["elevation"]) != (first["azimuth"], first["elevation"])
    assert visible_share(scene.model, scene.data, bodies, view, asset.bounds) >= VISIBLE_ENOUGH


def test_grasp_view_keeps_the_side_view_when_the_object_is_in_sight():
    from graspbench.viz import grasp_view

    T = np.array([[0.0, 0.0, 1.0, -0.15], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    # ARMAR-III open, 15 cm from the apple's origin, approaching it along the world's +x (its GCP +z)
    hand, asset, scene = _grasp_scene("armar3_right", "apple", T, None)
    view = grasp_view(scene.model, scene.data, scene.model.geom_bodyid[scene.object_geoms], T, hand.approach_axis,
                      asset.bounds)
    side = np.cross(T[:3, :3] @ hand.approach_axis, [0.0, 0.0, 1.0])
    assert view["azimuth"] == float(np.degrees(np.arctan2(side[1], side[0]))) and view["elevation"] == -25.0


def test_paper_agreement_is_the_per_object_correlation():
    """`r vs paper`: Pearson r of our per-object simox force closure with the paper's, recomputed here."""
    from graspbench.report import PAPER_TABLE1, paper_agreement

    names = list(PAPER_TABLE1)[:6]
    rng = np.random.default_rng(0)
    ours = rng.uniform(size=len(names))
    rows = [{"object": n, "valid": 1.0, "protocols": {"simox": {"force_closure": float(v), "force_closure_valid": float(v),
                                                               "quality": 0.1 * float(v)}}} for n, v in zip(names, ours)]
    ag = paper_agreement(rows, ["simox"])
    expect = np.corrcoef(ours, [PAPER_TABLE1[n]["force_closure"] for n in names])[0, 1]
    assert ag["objects"] == 6 and ag["force_closure"] == pytest.approx(expect, abs=1e-12)
    assert ag["valid"] is None  # constant: no correlation defined
    assert paper_agreement(rows, ["classical"])["force_closure"] is None  # the paper's numbers are Simox's


def test_another_hands_table_does_not_show_the_papers_values():
    """The paper's Table I is ARMAR-III's: beside another hand's run it is left out (cells, mean row,
    agreement)."""
    from graspbench.quality import get_protocol

    t = aggregate(four_bleach(), n_boot=5)
    meta = {"task": "t@parallel_gripper", "method": "m", "hand": "parallel_gripper", "perturbations": 4,
            "protocol": "simox", "protocols": [get_protocol(n).to_dict() for n in ("simox", "classical", "soft")]}
    md = markdown(t, title="gripper", meta=meta)
    assert "(96%)" not in md and "paper (Schmidt et al. 2018, Simox)" not in md  # bleach's paper valid: 96%
    assert "this run's hand is `parallel_gripper`" in md
    armar = markdown(t, title="armar", meta=meta | {"hand": "armar3_right", "task": "table1-quick"})
    assert "(96%)" in armar


def test_leaderboard_counts_objects_and_marks_a_run_not_as_written(tmp_path):
    """The objects column: `n_objects` of table1.json where recorded, else the per-object rows with samples
    (an older table); a run with `as_written: false` is marked ‡ (Markdown) / False (CSV); the site shows both."""
    from graspbench.site import build_site

    _write_result(tmp_path, "table1-quick", "dcnn", 0.6)  # older table1.json: no objects / as_written
    _write_result(tmp_path, "table1-quick~1a2b3c", "oracle", 0.8, objects=["apple"], n_objects=1, as_written=False,
                  hand="armar3_right")
    md, csv_path = leaderboard.rebuild(tmp_path)
    rows = {r["method"]: r for r in csv.DictReader(csv_path.open())}
    assert rows["dcnn"]["objects"] == "1" and rows["dcnn"]["as written"] == "True"
    assert rows["oracle"]["objects"] == "1" and rows["oracle"]["as written"] == "False"
    assert rows["paper (Schmidt et al. 2018)"]["objects"] == "19"
    text = md.read_text()
    assert "| table1-quick~1a2b3c ‡ | armar3_right | oracle | simox | 1 |" in text
    assert "| table1-quick | armar3_right | dcnn | simox | 1 |" in text and leaderboard.NOT_AS_WRITTEN in text
    index = build_site(tmp_path, tmp_path / "site").path.read_text()
    assert index.count('<span class="nw">table1-quick~1a2b3c</span> <span class="dagger as-written"') == 2  # both tables
    assert index.count('class="dagger as-written"') == 2 and "not its task as written" in index
    assert "<th>objects</th>" in index


def test_run_scope_reads_older_tables_and_names_bad_fields():
    t = aggregate([rec("apple", 0), rec("cup", 0)], n_boot=5)
    t["objects"].append({"object": "empty", "samples": 0})
    assert leaderboard.run_scope({"meta": {}, "table": t}) == {"objects": ["apple", "cup"], "n_objects": 2,
                                                               "as_written": True}
    with pytest.raises(ValueError, match="n_objects"):
        leaderboard.run_scope({"meta": {"n_objects": "19"}, "table": t})
    with pytest.raises(ValueError, match="as_written"):
        leaderboard.run_scope({"meta": {"as_written": "yes"}, "table": t})


def test_another_task_or_hand_is_not_headed_table_i(tmp_path):
    """Only table1 / table1-quick with ARMAR-III are set beside the paper: another task's Markdown has no
    "Table I" heading and no "(paper)" values."""
    t = aggregate([rec("apple", i) for i in range(3)], n_boot=5)
    md = markdown(t, title="Table I — task `mine`, method `dcnn`", meta={"task": "mine", "method": "dcnn",
                                                                        "hand": "armar3_right"})
    assert not [h for h in md.splitlines() if h.startswith("#") and "Table I" in h], md
    assert "(–)" not in md and "(100%)" not in md and "(paper)" not in md
    paper = markdown(t, title="Table I — task `table1-quick`", meta={"task": "table1-quick", "hand": "armar3_right"})
    assert "## Table I — protocol `simox`" in paper and "(100%)" in paper
    # table1.json carries the same title as the Markdown (another hand on a paper task: not "Table I")
    from graspbench.report import read_table, write_table

    meta = {"task": "table1-quick@shadow_hand_right", "hand": "shadow_hand_right", "method": "dcnn"}
    write_table(tmp_path / "other", t, title="Table I — task `table1-quick@shadow_hand_right`", meta=meta)
    assert read_table(tmp_path / "other" / "table1.json")["title"].startswith("Results — task")
    write_table(tmp_path / "paper", t, title="Table I — task `table1-quick`", meta={"task": "table1-quick"})
    assert read_table(tmp_path / "paper" / "table1.json")["title"].startswith("Table I — task")
