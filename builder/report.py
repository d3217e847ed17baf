"""The build report: per-family counts, failures, stage timings, sizes.

Computed from the database itself (every meta and failure record carries its
stage timings), so a resumed build reports on all its entries, not only on
those of the last run.
"""

from __future__ import annotations

from builder.pipeline import STAGES


def _stage_stats(samples):
    """{stage: {n, sum, mean, max}} of a list of timing dicts (seconds)."""
    out = {}
    for stage in STAGES:
        values = [float(t[stage]) for t in samples if stage in t]
        if values:
            out[stage] = {"n": len(values), "sum": sum(values), "mean": sum(values) / len(values),
                          "max": max(values)}
    return out


def build_report(meta_records, failure_records, wall_seconds, data_bytes, workers, backend, resumed_from):
    """The report stored in the manifest.

    Parameters
    ----------
    meta_records : iterable of (id, meta dict)
    failure_records : iterable of (id, failure dict)
    wall_seconds : float, wall time of this run
    data_bytes : int, size of data.mdb
    workers : int, backend : str ("process" or "dask")
    resumed_from : int, entries and failures already present when this run started

    Returns
    -------
    dict (msgpack/JSON friendly)
    """
    families = {}
    timings = []
    payload_bytes = 0
    for _, meta in meta_records:
        fam = families.setdefault(meta["family"], {"entries": 0, "failures": 0})
        fam["entries"] += 1
        timings.append(meta.get("timings", {}))
        payload_bytes += int(meta.get("payload_bytes", 0))
    failures = []
    for fid, rec in failure_records:
        fam = families.setdefault(rec["family"], {"entries": 0, "failures": 0})
        fam["failures"] += 1
        failures.append({"id": fid, "name": rec.get("name"), "family": rec["family"], "stage": rec["stage"],
                         "reason": rec["reason"]})
    by_stage = {}
    for f in failures:
        by_stage[f["stage"]] = by_stage.get(f["stage"], 0) + 1
    return {
        "families": families,
        "failures": failures,
        "failures_by_stage": by_stage,
        "timings": _stage_stats(timings),
        "wall_seconds": float(wall_seconds),
        "workers": int(workers),
        "backend": backend,
        "resumed_from": int(resumed_from),
        "payload_bytes": payload_bytes,
        "data_bytes": int(data_bytes),
    }


def format_report(manifest):
    """Human-readable text of a manifest's report (str)."""
    r = manifest.get("report") or {}
    lines = [f"database {manifest.get('name')!r}: {manifest.get('entries')} entries, "
             f"{manifest.get('failures')} failures of {manifest.get('tasks')} tasks "
             f"({'complete' if manifest.get('complete') else 'INCOMPLETE'})"]
    if "wall_seconds" in r:
        lines.append(f"wall time {r['wall_seconds']:.1f} s with {r.get('workers')} {r.get('backend')} workers"
                     + (f" (resumed after {r['resumed_from']} done)" if r.get("resumed_from") else ""))
    for fam, c in sorted((r.get("families") or {}).items()):
        lines.append(f"  {fam:12s} {c['entries']:6d} entries {c['failures']:4d} failures")
    stats = r.get("timings") or {}
    if stats:
        lines.append(f"  {'stage':16s} {'n':>6s} {'sum s':>9s} {'mean s':>8s} {'max s':>8s}")
        for stage, s in stats.items():
            lines.append(f"  {stage:16s} {s['n']:6d} {s['sum']:9.1f} {s['mean']:8.3f} {s['max']:8.3f}")
    for f in (r.get("failures") or [])[:20]:
        lines.append(f"  failed {f['id']} {f['name']}: [{f['stage']}] {f['reason']}")
    if len(r.get("failures") or []) > 20:
        lines.append(f"  ... and {len(r['failures']) - 20} more failures")
    if "data_bytes" in r:
        lines.append(f"data.mdb {r['data_bytes'] / 2**20:.1f} MiB, payloads {r['payload_bytes'] / 2**20:.1f} MiB")
    if manifest.get("checksum"):
        lines.append(f"checksum {manifest['checksum']}")
    return "\n".join(lines)
