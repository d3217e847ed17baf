"""Smoke test of bench/evaluate.py on the tiny database: every artefact and metric, and checks that can fail.

The figures of a 60-entry database say nothing about the targets, so the
thresholds here are invariants of the harness, not the targets: the answer's
own inertia equals the exact one, the similarity-adapted IoU in the query's
frame equals the search IoU in the normalized frames (IoU is similarity
invariant), exact search equals brute force, every ground-truth level is
finer than the builder's, fragments are convex and of genus 0. To stay fast, the ground truth here uses linear
tets (``--gt-order 1``) on two coarse levels; its P2 machinery is tested
against Timoshenko in ``test_ground_truth.py``.
"""

import json
import os

import pytest

from bench import evaluate
from bench.eval_descriptors import all_variants
from tests.tinydb import tiny_db_path

METRICS = (
    "Targets, per set", "inertia-tensor error of the adapted entry", "first-6 frequency error, median",
    "first-6 frequency error, p90", "IoU of the adapted entry", "convex queries answered by a holed entry",
    "genus of the answer differs", "Physics of the answer against the ground truth", "cents med / p90",
    "## Ground truth", "compute per query", "within 1%", "median IoU", "median regret", "p90 regret",
    "= oracle", "principal moments med / p90", "tensor med", "freq med / p90", "volume med", "GT volume med",
    "exact = brute force", "paper r=6 miss rate", "online median", "lookup median", "describe (Python)",
    "search", "payload", "speed-up median", "HTTP median", "Time per fragment vs database size",
    "analytic boxes", "within 5%", "Per family", "genus mismatch",
)
OWN_INERTIA_REL_TOL = 1e-9
SIMILARITY_IOU_ABS_TOL = 0.05
"""Two ray-parity grids (32^3 in quick mode) on boxes that differ by a rotation."""


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory):
    out = tmp_path_factory.mktemp("evaluation")
    gt_cache = tmp_path_factory.mktemp("gt-cache")
    args = evaluate.parse_args(["--db", tiny_db_path(), "--quick", "--queries", "1", "--out", str(out),
                                "--gt-cache", str(gt_cache), "--gt-order", "1", "--gt-levels", "0.09", "0.08",
                                "--online", "1", "--sets", "in_family", "fragment", "--no-http",
                                "--silent"])
    return out, evaluate.run(args)


def test_artefacts(evaluation):
    out, _ = evaluation
    from PIL import Image

    for name in ("report.md", "results.json", "errors_by_descriptor.png", "time_vs_db_size.png",
                 "speedup_vs_error.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    for name in ("errors_by_descriptor.png", "time_vs_db_size.png", "speedup_vs_error.png"):
        with Image.open(os.path.join(out, name)) as im:
            assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100


def test_report_has_every_metric_and_descriptor(evaluation):
    out, results = evaluation
    text = open(os.path.join(out, "report.md")).read()
    for m in METRICS:
        assert m in text, m
    for s in ("in_family", "fragment"):
        assert f"## {s}: every descriptor" in text
        assert f"### {s} (" in text
    for v in all_variants():
        assert f"| {v.label}" in text, v.label
    for adapt in results["adapt_modes"]:
        assert f"| {adapt} |" in text


def test_results_per_query(evaluation):
    out, results = evaluation
    data = json.load(open(os.path.join(out, "results.json")))
    assert {q["set"] for q in data["queries"]} == {"in_family", "fragment"}
    labels = {v.label for v in all_variants()}
    default = results["default"]
    for q in results["queries"]:
        assert set(q["variants"]) == labels
        assert 0.0 <= q["oracle"]["iou"] <= 1.0
        for lab, rec in q["variants"].items():
            assert rec["regret"] >= -1e-12  # the oracle maximizes IoU over a superset of the retrieved pairs
            assert {"inertia", "inertia_tensor", "freq", "cents", "volume", "volume_gt"} <= set(rec["errors"])
            if lab != "moment":
                assert rec["exact_agrees"]  # exact mode equals brute force
        sim = q["variants"][default]["physics"]["similarity"]
        assert abs(sim["iou"] - q["variants"][default]["iou"]) < SIMILARITY_IOU_ABS_TOL
        assert set(q["variants"][default]["physics"]) == set(results["adapt_modes"])
        if "query_mass" in q:
            assert q["query_mass"]["inertia_tensor"] < OWN_INERTIA_REL_TOL
        assert {"describe", "search", "payload", "total", "stretched"} <= set(q["lookup"])
        answer = q["variants"][default]
        if q["lookup"]["entry_id"] == answer["entry_id"] and "stretch" in answer["physics"]["affine"]:
            # The timed lookup adapts with the evaluated answer's guards: the same stretch decision.
            assert q["lookup"]["stretched"] == answer["physics"]["affine"]["stretch"]["applied"], q["qid"]
    assert data["scaling"] and all(r["exact_s"] > 0 for r in data["scaling"])
    assert data["iou_check"]["cases"] > 0


def test_ground_truth_is_finer_than_the_builder(evaluation):
    _, results = evaluation
    g = results["gt_settings"]
    assert g["levels"] == [0.09, 0.08] and g["order"] == 1
    for rec in results["ground_truth"]:
        assert rec["levels"] and all(lv["fac"] < g["builder_edge_length_fac"] for lv in rec["levels"])
        assert rec["mass"]["volume"] > 0


def test_topology_of_the_queries(evaluation):
    _, results = evaluation
    for q in results["queries"]:
        if q["set"] == "fragment":
            assert q["topology"]["convex"] and q["topology"]["genus"] == 0
        rec = q["variants"][results["default"]]
        assert rec["genus_mismatch"] == (q["topology"]["genus"] != rec["entry_genus"])
