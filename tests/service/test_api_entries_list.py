"""GET /v1/entries on a real uvicorn server (the tiny database): the pages walk every entry in id
order, once; a filter (family, tet counts, lowest frequency, ranges of named parameters) keeps
exactly the entries that pass it; each summary is the entry's meta record as the store reads it;
bad parameters, an unknown family, an empty range, a malformed parameter range and a parameter
the family's entries lack are typed 422s.

The reference is the database read with the store's own reader (ids and meta records), not the
route's code.
"""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from support import Server, make_root

from shapedb.wire import decode_array
from store import DatabaseReader

MSGPACK = "application/msgpack"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """(server, {entry id: meta record}, manifest) of a copy of the tiny database."""
    root, db = make_root(tmp_path_factory.mktemp("entries_list"))
    r = DatabaseReader(str(db))
    metas = {i: r.meta(i) for i, _ in r.iter_descriptors()}
    manifest = r.manifest
    r.close()
    with Server(db, root) as s:
        yield s, metas, manifest


@pytest.fixture(scope="module")
def http(served):
    with served[0].client() as c:
        yield c


def walk(http, limit, **params):
    """Every page of GET /v1/entries at ``limit`` per page: (the summaries, the totals seen). A
    list value is a repeated query parameter (``param=[...]``)."""
    out, totals, offset = [], set(), 0
    while True:
        r = http.get("/v1/entries", params={"limit": limit, "offset": offset, "arrays": "lists", **params})
        assert r.status_code == 200, r.text
        page = r.json()
        assert (page["offset"], page["limit"]) == (offset, limit)
        totals.add(page["total"])
        out += page["entries"]
        if not page["entries"]:
            return out, totals
        offset += limit


def test_pages_walk_every_entry_in_id_order_once(served, http):
    _, metas, manifest = served
    got, totals = walk(http, 7)
    assert [e["entry_id"] for e in got] == sorted(metas)
    assert totals == {len(metas)} == {http.get("/v1/info").json()["entries"]}
    first = http.get("/v1/entries").json()
    assert first["database"]["version"] == manifest["checksum"]
    assert len(first["entries"]) == min(50, len(metas)) and first["family"] is None


def test_summary_is_the_meta_record(served, http):
    _, metas, _ = served
    got, _ = walk(http, 1000)
    for e in got:
        m = metas[e["entry_id"]]
        assert (e["name"], e["family"], e["params"], e["counts"]) == (m["name"], m["family"], m["params"], m["counts"])
        assert e["frequencies_hz"] == decode_array(m["frequencies_hz"]).tolist()


def test_typed_and_msgpack_forms_carry_the_same_frequencies(served, http):
    _, metas, _ = served
    typed = http.get("/v1/entries", params={"limit": 5}).json()["entries"]
    packed = msgpack.unpackb(http.get("/v1/entries", params={"limit": 5, "arrays": "lists"},
                                      headers={"Accept": MSGPACK}).content)["entries"]
    for t, p in zip(typed, packed):
        want = decode_array(metas[t["entry_id"]]["frequencies_hz"])
        np.testing.assert_array_equal(decode_array(t["frequencies_hz"]), want)  # base64 in JSON
        np.testing.assert_array_equal(decode_array(p["frequencies_hz"]), want)  # bin in msgpack


def test_family_filter_keeps_exactly_that_family(served, http):
    _, metas, manifest = served
    assert manifest["families"]
    for family in manifest["families"]:
        got, totals = walk(http, 4, family=family)
        want = sorted(i for i, m in metas.items() if m["family"] == family)
        assert [e["entry_id"] for e in got] == want
        assert totals == {len(want)}
        assert {e["family"] for e in got} <= {family}


def lowest_hz(meta) -> float:
    return float(decode_array(meta["frequencies_hz"])[0])


def test_tet_and_frequency_ranges_keep_exactly_the_entries_inside(served, http):
    _, metas, manifest = served
    tets = sorted(m["counts"]["tets"] for m in metas.values())
    hz = sorted(lowest_hz(m) for m in metas.values())
    t_lo, t_hi = tets[len(tets) // 4], tets[3 * len(tets) // 4]
    f_lo, f_hi = hz[len(hz) // 5], hz[4 * len(hz) // 5]
    family = next(iter(manifest["families"]))
    cases = [({"min_tets": t_lo}, lambda m: m["counts"]["tets"] >= t_lo),
             ({"max_tets": t_hi}, lambda m: m["counts"]["tets"] <= t_hi),
             ({"min_tets": t_lo, "max_tets": t_lo}, lambda m: m["counts"]["tets"] == t_lo),
             ({"min_hz": f_lo, "max_hz": f_hi}, lambda m: f_lo <= lowest_hz(m) <= f_hi),
             ({"family": family, "min_tets": t_lo, "max_hz": f_hi},
              lambda m: m["family"] == family and m["counts"]["tets"] >= t_lo and lowest_hz(m) <= f_hi)]
    for params, keep in cases:
        got, totals = walk(http, 9, **params)
        want = sorted(i for i, m in metas.items() if keep(m))
        assert 0 < len(want) < len(metas) or params.get("family"), params  # the case discriminates
        assert [e["entry_id"] for e in got] == want, params
        assert totals == {len(want)}, params


@pytest.mark.parametrize("params", [{"min_tets": 10, "max_tets": 9}, {"min_hz": 2.0, "max_hz": 1.0}])
def test_empty_range_is_invalid_request(http, params):
    r = http.get("/v1/entries", params=params)
    assert r.status_code == 422
    assert r.json()["error"]["code"] == "invalid_request" and "exceeds" in r.json()["error"]["message"]


def test_offset_past_the_end_is_an_empty_page(served, http):
    _, metas, _ = served
    page = http.get("/v1/entries", params={"offset": len(metas) + 10}).json()
    assert page["entries"] == [] and page["total"] == len(metas)


@pytest.mark.parametrize("params", [{"limit": 0}, {"limit": 1001}, {"offset": -1}, {"limit": "x"},
                                    {"family": ""}, {"arrays": "csv"}, {"min_tets": -1}, {"max_tets": "many"},
                                    {"min_hz": "nan"}, {"max_hz": "inf"}, {"min_hz": -1.0}])
def test_bad_parameters_are_invalid_request(http, params):
    r = http.get("/v1/entries", params=params)
    assert r.status_code == 422
    assert r.json()["error"]["code"] == "invalid_request"


def test_unknown_family_is_invalid_request_naming_the_families(served, http):
    _, _, manifest = served
    r = http.get("/v1/entries", params={"family": "no-such-family"})
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["code"] == "invalid_request" and "no-such-family" in err["message"]
    assert all(f in err["message"] for f in manifest["families"])


def in_range(meta, name, lo, hi) -> bool:
    """The reference: the meta record has the number ``params[name]`` within [lo, hi] (None: no bound)."""
    value = (meta.get("params") or {}).get(name)
    return isinstance(value, (int, float)) and (lo is None or value >= lo) and (hi is None or value <= hi)


def spec(name, lo, hi) -> str:
    return f"{name}:{'' if lo is None else repr(lo)}:{'' if hi is None else repr(hi)}"


def param_cases(metas, manifest):
    """(filter, keep) pairs: for each parameter name of the entries, a two-sided, a lower-only and an
    upper-only range around its median value, on all entries and on each family that has it; two
    names at once; a parameter range with the tet and family filters."""
    values: dict[str, list[float]] = {}
    for m in metas.values():
        for k, v in (m.get("params") or {}).items():
            values.setdefault(k, []).append(v)
    cases = []
    for name, vs in sorted(values.items()):
        vs = sorted(set(vs))
        lo, hi = vs[len(vs) // 3], vs[(2 * len(vs)) // 3]
        for a, b in ((lo, hi), (lo, None), (None, hi)):
            cases.append(({"param": [spec(name, a, b)]}, lambda m, n=name, a=a, b=b: in_range(m, n, a, b)))
            for family in manifest["families"]:
                if any(m["family"] == family and name in (m.get("params") or {}) for m in metas.values()):
                    cases.append(({"family": family, "param": [spec(name, a, b)]},
                                  lambda m, f=family, n=name, a=a, b=b: m["family"] == f and in_range(m, n, a, b)))
    b_mid, c_mid = sorted(values["b"])[len(values["b"]) // 2], sorted(values["c"])[len(values["c"]) // 2]
    cases.append(({"param": [spec("b", None, b_mid), spec("c", c_mid, None)]},
                  lambda m: in_range(m, "b", None, b_mid) and in_range(m, "c", c_mid, None)))
    cases.append(({"param": [spec("b", 0.2, None), spec("b", None, 0.5)]}, lambda m: in_range(m, "b", 0.2, 0.5)))
    tets = sorted(m["counts"]["tets"] for m in metas.values())
    t_lo = tets[len(tets) // 4]
    cases.append(({"family": "box", "min_tets": t_lo, "param": [spec("c", None, c_mid)]},
                  lambda m: m["family"] == "box" and m["counts"]["tets"] >= t_lo and in_range(m, "c", None, c_mid)))
    return cases


def test_parameter_ranges_keep_exactly_the_entries_inside(served, http):
    _, metas, manifest = served
    cases = param_cases(metas, manifest)
    discriminating = 0
    for params, keep in cases:
        got, totals = walk(http, 11, **params)
        want = sorted(i for i, m in metas.items() if keep(m))
        assert [e["entry_id"] for e in got] == want, params
        assert totals == {len(want)}, params
        assert all(keep(metas[e["entry_id"]]) for e in got), params
        discriminating += 0 < len(want) < len(metas)
    assert discriminating >= len(cases) - 2  # nearly every case keeps some entries and drops others


def test_an_entry_without_the_parameter_does_not_pass(served, http):
    _, metas, _ = served
    got, _ = walk(http, 1000, param="c::")  # no bounds: the entries that have a number c
    want = sorted(i for i, m in metas.items() if "c" in (m.get("params") or {}))
    assert [e["entry_id"] for e in got] == want
    assert 0 < len(want) < len(metas)


@pytest.mark.parametrize("value", ["b", "b:1", "b:1:2:3x", ":0:1", "", "b:x:1", "b:0:y", "b:nan:", "b::inf",
                                   "b:-inf:0", "b:1e999:", "b:0.5:0.2", "b" * 300 + ":0:1"])
def test_malformed_parameter_range_is_invalid_request(http, value):
    r = http.get("/v1/entries", params={"param": value})
    assert r.status_code == 422, value
    assert r.json()["error"]["code"] == "invalid_request", value
    assert "param" in r.json()["error"]["message"], value


def test_too_many_parameter_ranges_is_invalid_request(http):
    r = http.get("/v1/entries", params={"param": ["b::"] * 33})
    assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request"
    assert http.get("/v1/entries", params={"param": ["b::"] * 32}).status_code == 200


def test_unknown_parameter_is_invalid_request_naming_the_family_parameters(served, http):
    _, metas, _ = served
    box = sorted({k for m in metas.values() if m["family"] == "box" for k in m["params"]})
    assert "h" not in box and any("h" in m["params"] for m in metas.values())
    r = http.get("/v1/entries", params={"family": "box", "param": "h:0:1"})  # a parameter of other families
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["code"] == "invalid_request" and "'h'" in err["message"] and "box" in err["message"]
    assert all(k in err["message"] for k in box)
    r = http.get("/v1/entries", params={"param": "no_such_param:0:1"})  # no entry of any family has it
    assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request"
    assert "no_such_param" in r.json()["error"]["message"]
