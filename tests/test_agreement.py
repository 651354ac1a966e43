"""ROC AUC of the analytic scores against the hold test (graspbench.physics.agreement): hand-computed
cases, the pair-counting reference, the bootstrap interval and the confusion table."""

import numpy as np
import pytest

from graspbench.physics.agreement import agreement, bootstrap_auc, markdown, roc_auc, roc_auc_reference

# rank sums vs pair counts: the same rational number, apart from float summation order
AUC_TOL = 1e-12


def test_auc_of_a_hand_computed_case():
    # held scores 0.35, 0.8; dropped 0.1, 0.4: of the 4 (held, dropped) pairs the held one is higher in
    # 3 (0.35 > 0.1, 0.8 > 0.1, 0.8 > 0.4) -> 3/4
    assert roc_auc([0.1, 0.4, 0.35, 0.8], [0, 0, 1, 1]) == pytest.approx(0.75)


def test_auc_with_ties_counts_half():
    # held {1, 0, 1}, dropped {1, 0}: pairs (1,1) ½, (1,0) 1, (0,1) 0, (0,0) ½, (1,1) ½, (1,0) 1 -> 3.5/6
    assert roc_auc([1, 1, 0, 0, 1], [1, 0, 0, 1, 1]) == pytest.approx(3.5 / 6)


def test_auc_extremes_and_undefined():
    assert roc_auc([0, 0, 1, 1], [0, 0, 1, 1]) == 1.0
    assert roc_auc([1, 1, 0, 0], [0, 0, 1, 1]) == 0.0
    assert roc_auc([0.3, 0.3, 0.3], [1, 0, 1]) == 0.5
    assert roc_auc([0.1, 0.2], [1, 1]) is None


def test_auc_matches_pair_counting_on_random_scores():
    rng = np.random.default_rng(3)
    for _ in range(20):
        s = rng.integers(0, 5, size=40) / 4.0  # many ties
        y = rng.random(40) < 0.4
        assert roc_auc(s, y) == pytest.approx(roc_auc_reference(s, y), abs=AUC_TOL)


def test_bootstrap_interval_contains_the_estimate_and_is_seeded():
    rng = np.random.default_rng(0)
    y = rng.random(200) < 0.5
    s = y + rng.normal(0, 1.0, 200)
    a = bootstrap_auc(s, y, n_boot=500, seed=7)
    assert a["ci"][0] < a["auc"] < a["ci"][1]
    assert 0.6 < a["auc"] < 0.9
    assert bootstrap_auc(s, y, n_boot=500, seed=7) == a
    assert bootstrap_auc(s, y, n_boot=500, seed=8)["ci"] != a["ci"]
    # one bootstrap replicate by hand: the vectorised ranks give the same AUC as roc_auc
    idx = np.random.default_rng(7).integers(0, 200, size=(500, 200))
    one = bootstrap_auc(s, y, n_boot=1, seed=7)
    assert one["ci"][0] == pytest.approx(roc_auc(s[idx[0]], y[idx[0]]), abs=AUC_TOL)


def _rec(fc, held, *, simox_q=0.0, soft=0.0, rob=0.0, tested=True, failure=""):
    return {"force_closure": fc, "robustness": rob, "held": held, "hold_tested": tested, "hold_failure": failure,
            "protocols": {"simox": {"force_closure": fc, "quality": simox_q},
                          "classical": {"force_closure": False, "quality": 0.0},
                          "soft": {"force_closure": fc, "quality": soft}}}


def test_agreement_table_and_confusion():
    recs = [_rec(True, True, simox_q=0.3, soft=0.02, rob=0.9), _rec(True, False, simox_q=0.1, soft=0.01, rob=0.2),
            _rec(False, True, rob=0.5), _rec(False, False), _rec(False, False),
            _rec(True, True, tested=False), _rec(True, False, failure="diverged: ...")]
    t = agreement(recs, n_boot=200, seed=0, hand="h", headline="simox")
    assert (t["samples"], t["hold_tested"], t["diverged"], t["used"], t["held"]) == (7, 6, 1, 5, 2)
    assert t["confusion_force_closure_vs_hold"] == {"fc_held": 1, "fc_dropped": 1, "no_fc_held": 1, "no_fc_dropped": 2}
    by = {r["predictor"]: r for r in t["predictors"]}
    assert set(by) == {"simox_force_closure", "simox_quality", "classical_epsilon", "soft_epsilon", "robustness",
                       "nominal_force_closure"}
    # FC: held {1, 0}, dropped {1, 0, 0}: pairs 1v1 ½, 1v0 1, 1v0 1, 0v1 0, 0v0 ½, 0v0 ½ -> 3.5/6
    assert by["nominal_force_closure"]["auc"] == pytest.approx(3.5 / 6)
    # robustness: held {0.9, 0.5}, dropped {0.2, 0, 0}: every pair right -> 1
    assert by["robustness"]["auc"] == 1.0
    assert by["classical_epsilon"]["auc"] == 0.5  # all zero
    assert "| force closure | 1 | 1 |" in markdown(t)


def test_agreement_leaves_out_scores_a_run_did_not_record():
    recs = [_rec(True, True), _rec(False, False)]
    for r in recs:
        del r["protocols"]["classical"]
    names = {r["predictor"] for r in agreement(recs, n_boot=10)["predictors"]}
    assert "classical_epsilon" not in names and "soft_epsilon" in names
