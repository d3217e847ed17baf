"""Reading mesh files (OBJ, STL, PLY, OFF, GLB) with trimesh.

Outside the geometry core: trimesh is an optional extra (``shapedb[files]``).
"""

from __future__ import annotations

import os

import numpy as np

from shapedb.errors import MeshError

FORMATS = ("obj", "stl", "ply", "off", "glb", "gltf")


class MeshFileError(MeshError):
    code = "mesh_file"


def load_mesh_bytes(data: bytes, file_type: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and faces (m, 3) int64 of a mesh file's bytes.

    Every geometry of a scene is concatenated. Vertices are not merged or
    repaired here: validation is the protocol's job.
    """
    try:
        import trimesh
    except ImportError:
        raise MeshFileError("reading mesh files needs trimesh: pip install 'shapedb[files]'") from None
    import io

    file_type = file_type.lower().lstrip(".")
    if file_type not in FORMATS:
        raise MeshFileError(f"unsupported mesh format {file_type!r}; use one of {FORMATS}")
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=file_type, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types on malformed files
        raise MeshFileError(f"cannot read the {file_type} data: {type(exc).__name__}: {exc}") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    return vertices, faces


def load_mesh_file(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and faces (m, 3) int64 of a mesh file, by its extension."""
    ext = os.path.splitext(str(path))[1]
    with open(path, "rb") as fh:
        return load_mesh_bytes(fh.read(), ext)
