"""Smoke test of bench/evaluate.py on the tiny database: every artefact and every metric is produced.

No thresholds: the figures of a 52-entry database say nothing about the
targets; this only checks that the harness runs end to end.
"""

import json
import os

import pytest

from bench import evaluate
from bench.eval_descriptors import all_variants
from tests.tinydb import tiny_db_path

METRICS = (
    "median principal-moment error", "median first-6 frequency error", "within 1% of the oracle",
    "median IoU", "median regret", "p90 regret", "= oracle", "principal moments med / p90", "tensor med",
    "freq med / p90", "volume med", "GT volume med", "exact = brute force", "paper r=6 miss rate", "online median",
    "lookup median", "describe (Python)", "search", "payload", "speed-up median", "HTTP median",
    "Time per fragment vs database size", "analytic boxes", "Ground-truth failures", "within 5%", "Per family",
)


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory):
    out = tmp_path_factory.mktemp("evaluation")
    args = evaluate.parse_args(["--db", tiny_db_path(), "--quick", "--queries", "2", "--out", str(out),
                                "--silent"])
    return out, evaluate.run(args)


def test_artefacts(evaluation):
    out, _ = evaluation
    from PIL import Image

    for name in ("report.md", "results.json", "errors_by_descriptor.png", "time_vs_db_size.png",
                 "speedup_vs_error.png"):
        path = os.path.join(out, name)
        assert os.path.getsize(path) > 0, name
    for name in ("errors_by_descriptor.png", "time_vs_db_size.png", "speedup_vs_error.png"):
        with Image.open(os.path.join(out, name)) as im:
            assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100


def test_report_has_every_metric_and_descriptor(evaluation):
    out, _ = evaluation
    text = open(os.path.join(out, "report.md")).read()
    for m in METRICS:
        assert m in text, m
    for s in ("in_family", "fragment", "out_of_family"):
        assert f"## {s}: every descriptor" in text
    for v in all_variants():
        assert f"| {v.label}" in text, v.label


def test_results_per_query(evaluation):
    out, results = evaluation
    data = json.load(open(os.path.join(out, "results.json")))
    assert len(data["queries"]) == 7
    assert {q["set"] for q in data["queries"]} == {"in_family", "fragment", "out_of_family", "on_grid"}
    labels = {v.label for v in all_variants()}
    for q in results["queries"]:
        assert set(q["variants"]) == labels
        assert 0.0 <= q["oracle"]["iou"] <= 1.0
        for lab, rec in q["variants"].items():
            assert rec["regret"] >= -1e-12  # the oracle maximizes IoU over a superset of the retrieved pairs
            if q["gt_ok"]:
                assert set(rec["errors"]) == {"inertia", "inertia_tensor", "freq", "freq_max", "volume", "volume_gt"}
            if lab != "moment":
                assert rec["exact_agrees"]  # exact mode equals brute force
        assert {"describe", "search", "payload", "total"} <= set(q["lookup"])
    assert data["scaling"] and all(r["exact_s"] > 0 for r in data["scaling"])
    assert data["iou_check"]["cases"] > 0
