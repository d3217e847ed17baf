"""The manifest of a build (docs/database.md) and the build key that guards resuming."""

from __future__ import annotations

import hashlib
import json
import os

from builder.collision import COACD_THRESHOLD
from builder.pipeline import VARIANTS
from builder.shapes import FAMILIES, family_specs, user_mesh_files
from shapedb.wire import PROTOCOL
from store import layout

BUILDER_VERSION = "0.2.0"
"""Bump when the pipeline's output changes: a database of another version is rebuilt, not resumed."""


def _file_digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build_key(preset, options, from_meshes=None, limit=None):
    """Hex digest of everything that determines a database's content.

    Parameters
    ----------
    preset : str
    options : BuildOptions
    from_meshes : str or None, a directory of user meshes (names and contents count)
    limit : int or None, the preset shapes kept

    Returns
    -------
    str, 64 hex digits
    """
    user = []
    if from_meshes is not None:
        user = [(os.path.basename(p), _file_digest(p)) for p in user_mesh_files(from_meshes)]
    spec = {"builder_version": BUILDER_VERSION, "format_version": layout.FORMAT_VERSION, "preset": preset,
            "limit": limit, "options": options.to_dict(), "user_meshes": user}
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


def families_summary(preset, limit=None, user_count=0):
    """``families`` of the manifest: name -> {description, params, count} (counts of tasks)."""
    out = {}
    left = limit
    for fam in FAMILIES:
        n = len(family_specs(fam, preset))
        if left is not None:
            n = min(n, left)
            left -= n
        if n:
            out[fam.name] = {"description": fam.description, "params": list(fam.params), "count": n}
    if user_count:
        out["user"] = {"description": "user meshes (--from-meshes), sorted by file name", "params": [],
                       "count": user_count}
    return out


def initial_manifest(name, preset, options, key, tasks, families, created=None):
    """The manifest written when a build starts (``complete: false``)."""
    return {
        "format_version": layout.FORMAT_VERSION,
        "builder_version": BUILDER_VERSION,
        "name": name,
        "preset": preset,
        "build_key": key,
        "complete": False,
        "created": created or layout.utc_now(),
        "completed": None,
        "protocol": PROTOCOL,
        "grid": options.grid,
        "variants": list(VARIANTS),
        "families": families,
        "material": options.to_dict()["material"],
        "modes": options.n_modes,
        "element_order": options.element_order,
        "tetra": {"edge_length_fac": options.edge_length_fac, "thickness_fac": options.thickness_fac,
                  "epsilon": options.epsilon},
        "collision": {"max_pieces": options.max_pieces, "coacd_threshold": COACD_THRESHOLD,
                      "sectors": options.sectors},
        "tasks": tasks,
        "entries": 0,
        "failures": 0,
        "checksum": None,
        "report": {},
    }
