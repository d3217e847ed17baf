"""The same tasks on a Dask LocalCluster (two worker processes)."""

from builder.runner import build
from store.verify import verify_database


def test_dask_build(tmp_path):
    distributed = __import__("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        manifest = build("tiny", str(tmp_path / "db"), dask_address=cluster.scheduler_address, limit=4,
                         progress=False)
    assert manifest["complete"] and manifest["report"]["backend"] == "dask" and manifest["report"]["workers"] == 2
    assert manifest["entries"] + manifest["failures"] == 4 and manifest["entries"] >= 3
    assert verify_database(str(tmp_path / "db")) == []
