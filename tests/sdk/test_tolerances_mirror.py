"""clients/c/src/tolerances.h mirrors shapedb.geometry.tolerances: every constant both name is equal."""

from __future__ import annotations

import re
from pathlib import Path

from shapedb.geometry import tolerances

HEADER = Path(__file__).resolve().parents[2] / "clients" / "c" / "src" / "tolerances.h"


def test_c_constants_equal_the_python_ones():
    defines = dict(re.findall(r"^#define\s+([A-Z][A-Z0-9_]*)\s+(\S+)\s*$", HEADER.read_text(), re.M))
    shared = sorted(n for n in defines if isinstance(getattr(tolerances, n, None), (int, float)))
    required = {"SIMILARITY_TOL", "SKEW_TIE", "DEGENERATE_GAP", "GRID_MAX", "FRAME_TIE", "COORD_MAX", "EXTENT_MIN"}
    assert required <= set(shared)
    for name in shared:
        assert float(defines[name]) == float(getattr(tolerances, name)), name
