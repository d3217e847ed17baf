"""The backend of :func:`shapedb.geometry.describe`: the compiled C path or numpy.

``"c"`` is the C client's ``shapedb_describe`` (``clients/c/src``) compiled
into the SDK as ``shapedb._cdescribe`` when it is installed (see
``clients/python/setup.py``); ``"numpy"`` is the reference implementation in
this package. Both give the same descriptor (``tests/sdk/test_backends.py``).

The active backend is, in order: the one set by :func:`set_backend`, else the
environment variable ``SHAPEDB_DESCRIBE`` (``c`` or ``numpy``), else ``"c"``
when the extension is installed and ``"numpy"`` otherwise. Forcing ``"c"``
without the extension raises ImportError.

This module resolves the backend and calls the extension; its raw fields
become a Descriptor in ``shapedb.geometry.descriptor``.
"""

from __future__ import annotations

import os
from typing import Any

from shapedb import errors

try:
    from shapedb import _cdescribe
except ImportError as exc:  # installed without the extension (no compiler at build time)
    _cdescribe = None
    _IMPORT_ERROR: str = str(exc)
else:
    _IMPORT_ERROR = ""

BACKENDS = ("c", "numpy")
ENV_VAR = "SHAPEDB_DESCRIBE"
_forced: str | None = None

_ERRORS: dict[str, type[errors.ShapedbError]] = {
    cls.code: cls
    for cls in (errors.MeshShapeError, errors.EmptyMeshError, errors.NonFiniteError, errors.FaceIndexError,
                errors.DegenerateMeshError, errors.NotWatertightError, errors.DescriptorError, errors.WireError)
}
"""The SDK's error class of each C status name (shapedb_status_name is the SDK's error code)."""
DECLINED = ("limit_exceeded",)
"""C statuses that hand the call to the numpy path (a C context limit, e.g. more than 2^24 samples)."""


def compiled() -> bool:
    """True when the compiled describe (``shapedb._cdescribe``) is installed."""
    return _cdescribe is not None


def _check(name: str, source: str) -> str:
    if name not in BACKENDS:
        raise ValueError(f"{source} must be one of {BACKENDS}, got {name!r}")
    if name == "c" and _cdescribe is None:
        raise ImportError(f"the describe backend 'c' is not installed ({_IMPORT_ERROR}); reinstall shapedb "
                          "with a C compiler, or use 'numpy'")
    return name


def set_backend(name: str | None) -> str | None:
    """Force the describe backend (``"c"``, ``"numpy"``) or, with None, return to the default.

    Returns the previously forced backend (or None), so a caller can restore it.
    """
    global _forced
    previous = _forced
    _forced = None if name is None else _check(name, "the describe backend")
    return previous


def active_backend(backend: str | None = None) -> str:
    """The backend a describe call uses: ``backend`` when given, else the active one (see the module)."""
    if backend is not None:
        return _check(backend, "backend")
    if _forced is not None:
        return _forced
    env = os.environ.get(ENV_VAR, "")
    if env:
        return _check(env, ENV_VAR)
    return "c" if _cdescribe is not None else "numpy"


def c_describe(vertices: Any, faces: Any, kind: str, grid: int, occupancy: str) -> tuple | None:
    """The C describe's raw fields, or None when it declines (a C context limit).

    vertices : (n, 3) float64, C-contiguous, already validated (``check_arrays``)
    faces : (m, 3) int64, C-contiguous
    kind, grid, occupancy : valid options

    Returns ``(volume, center, scale, moments, frames, inertia, genus, closed,
    hull_fallback, inverted, degenerate)`` with the arrays as bytearrays and
    frames as ``((T, bits, centroids), ...)``. A mesh the C path refuses
    raises the SDK's typed error (same class and message as the numpy path).
    """
    if _cdescribe is None:
        raise ImportError(f"the describe backend 'c' is not installed ({_IMPORT_ERROR})")
    try:
        return _cdescribe.describe(vertices, faces, kind, grid, occupancy)
    except _cdescribe.Error as exc:
        _status, name, message = exc.args
        if name in DECLINED:
            return None
        if name == "out_of_memory":
            raise MemoryError(message) from None
        raise _ERRORS.get(name, errors.ShapedbError)(message) from None
