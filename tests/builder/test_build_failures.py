"""A shape that fails (open mesh, unreadable file via --from-meshes) is recorded, the build goes on."""

import trimesh

from builder.runner import build
from store import DatabaseReader
from store.verify import verify_database


def test_failures_are_recorded(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    box = trimesh.creation.box()
    trimesh.Trimesh(box.vertices, box.faces[:-1], process=False).export(meshes / "a_open.obj")
    (meshes / "b_garbage.stl").write_bytes(b"solid nonsense\n this is not a mesh")
    trimesh.creation.icosphere(2).export(meshes / "c_ball.ply")
    (meshes / "notes.txt").write_text("ignored: not a mesh suffix")
    out = str(tmp_path / "db")
    manifest = build("tiny", out, workers=2, limit=2, from_meshes=str(meshes), progress=False)
    assert manifest["complete"] and manifest["tasks"] == 5
    assert verify_database(out) == []
    reader = DatabaseReader(out)
    try:
        failures = dict(reader.iter_failures())
        metas = {i: reader.meta(i) for i, _ in reader.iter_descriptors()}
    finally:
        reader.close()
    assert set(metas) == {0, 1, 4} and metas[4]["family"] == "user" and metas[4]["name"] == "c_ball.ply"
    assert failures[2]["stage"] == "prepare" and "not closed" in failures[2]["reason"]
    assert failures[2]["name"] == "a_open.obj"
    assert failures[3]["stage"] in ("load", "prepare") and failures[3]["reason"]
    report = manifest["report"]
    assert report["families"]["user"] == {"entries": 1, "failures": 2}
    assert {f["id"] for f in report["failures"]} == {2, 3}
