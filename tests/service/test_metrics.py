"""service.metrics.LabelledHistogram against prometheus_client.Histogram, the reference."""

from __future__ import annotations

import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.parser import text_string_to_metric_families

from service.metrics import LATENCY_BUCKETS, SEARCH_BUCKETS, LabelledHistogram

LABELS = [("GET", "/v1/_empty"), ("POST", "/v1/match"), ("POST", "/v1/match/batch")]


def _samples(registry) -> set:
    """(name, sorted labels, value) of every sample but the _created series."""
    text = generate_latest(registry).decode()
    return {(s.name, tuple(sorted(s.labels.items())), s.value)
            for fam in text_string_to_metric_families(text) for s in fam.samples if not s.name.endswith("_created")}


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([LATENCY_BUCKETS, SEARCH_BUCKETS]),
       st.lists(st.tuples(st.sampled_from(LABELS),
                          st.one_of(st.sampled_from(list(LATENCY_BUCKETS) + list(SEARCH_BUCKETS) + [0.0]),
                                    st.floats(0.0, 20.0))), max_size=40))
def test_exposition_equals_prometheus_histogram(buckets, observations):
    """Same buckets (a value on a bound counts in it), counts and sums, label set by label set."""
    ours, ref = CollectorRegistry(), CollectorRegistry()
    h = LabelledHistogram("t_seconds", "doc", ["method", "route"], buckets, ours)
    r = Histogram("t_seconds", "doc", ["method", "route"], buckets=buckets, registry=ref)
    for labels, value in observations:
        h.observe(labels, value)
        r.labels(*labels).observe(value)
    assert _samples(ours) == _samples(ref)


def test_observations_from_threads_are_all_counted():
    registry = CollectorRegistry()
    h = LabelledHistogram("t_seconds", "doc", ["variant", "mode"], SEARCH_BUCKETS, registry)

    def work():
        for i in range(20_000):
            h.observe(("improved_voxel/surface", "exact"), (i % 7) * 1e-5)
    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    counts = {s.name: s.value for fam in text_string_to_metric_families(generate_latest(registry).decode())
              for s in fam.samples}
    assert counts["t_seconds_count"] == 80_000


def test_refuses_bad_buckets_and_label_counts():
    with pytest.raises(ValueError, match="strictly increasing"):
        LabelledHistogram("a_seconds", "doc", ["x"], [1.0, 0.5], CollectorRegistry())
    h = LabelledHistogram("b_seconds", "doc", ["x", "y"], [1.0], CollectorRegistry())
    with pytest.raises(ValueError, match="2 label values"):
        h.observe(("only-one",), 0.5)
