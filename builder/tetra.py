"""Tetrahedralization of a closed surface mesh with fTetWild (via pytetwild).

Why the compiled extension is loaded directly
---------------------------------------------
``pytetwild``'s package ``__init__`` imports its ``pytetwild.py`` module, which
pulls in ``pyvista`` (and through it ``vtk``, about 0.5 GB of wheels) even
though pyvista is only an *optional* extra of pytetwild, needed solely for its
``tetrahedralize_pv`` convenience wrapper. The builder needs nothing but the
fTetWild binding, so this module locates the package directory with
``importlib.util.find_spec("pytetwild")`` (which does *not* execute the
package ``__init__``) and loads the compiled ``PyfTetWildWrapper*.so`` from it
with ``importlib.machinery.ExtensionFileLoader``. pyvista is therefore never
imported and need not be installed.

This relies on the extension's file name and on the positional signature of
``PyfTetWildWrapper.tetrahedralize_mesh``, both private details of pytetwild
that were verified for 0.4.2; that is why ``pyproject.toml`` pins pytetwild to
``>=0.4,<0.5``. The extension is loaded lazily on the first call and cached.

Side file
---------
fTetWild writes a debug file ``__tracked_surface.stl`` into the current
working directory. To keep the caller's directory clean, the extension is run
with the working directory temporarily switched to a private temporary
directory (deleted afterwards). ``chdir`` is process-wide: a module lock
serializes calls, but other threads doing *relative* file I/O during a call
would be affected; the builder uses absolute paths.

Reproducibility
---------------
fTetWild 0.4.2 is *not* bit-reproducible, even with ``num_threads=1``: the
same icosphere gave 5154 to 5190 tets over six runs. Downstream results
(volumes, frequencies) agree within their tolerances, but a database build
is not byte-identical from run to run.
"""

from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import os
import pathlib
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from builder.arrays import check_cells
from builder.errors import TetrahedralizationError
from shapedb.geometry import tet_volumes

EXTENSION_NAME = "PyfTetWildWrapper"
"""Module name of pytetwild's compiled fTetWild binding."""

STOP_ENERGY = 10.0
"""fTetWild stops optimizing when the conformal AMIPS energy reaches this."""

NUM_OPT_ITER = 80
"""Maximum number of fTetWild optimization iterations."""

LOG_LEVEL = 6
"""fTetWild log level (6 = minimal); output is silenced anyway (quiet=True)."""

MIN_REL_TET_VOLUME = 1e-12
"""Tets with |volume| <= this times (bounding-box diagonal)^3 are dropped as degenerate."""


_CWD_LOCK = threading.Lock()


@contextmanager
def _in_scratch_directory() -> Iterator[None]:
    """Run the body with the working directory set to a fresh temporary directory."""
    with _CWD_LOCK, tempfile.TemporaryDirectory(prefix="shapedb-tetwild-") as scratch:
        previous = os.getcwd()
        os.chdir(scratch)
        try:
            yield
        finally:
            os.chdir(previous)


@functools.lru_cache(maxsize=1)
def _load_extension() -> ModuleType:
    """Load and cache pytetwild's compiled extension without importing pytetwild.

    Returns
    -------
    module
        The ``PyfTetWildWrapper`` extension module.

    Raises
    ------
    TetrahedralizationError
        If pytetwild is not installed or its extension cannot be loaded.
    """
    spec = importlib.util.find_spec("pytetwild")
    if spec is None or not spec.submodule_search_locations:
        raise TetrahedralizationError(
            "pytetwild is not installed; install the builder extra: "
            "pip install -e '.[builder]'"
        )
    candidates: list[pathlib.Path] = []
    for location in spec.submodule_search_locations:
        candidates.extend(sorted(pathlib.Path(location).glob(f"{EXTENSION_NAME}*.so")))
    if not candidates:
        raise TetrahedralizationError(
            f"pytetwild is installed but its compiled extension {EXTENSION_NAME}*.so was "
            f"not found in {list(spec.submodule_search_locations)}; reinstall the builder "
            "extra (pytetwild>=0.4,<0.5)"
        )
    path = str(candidates[0])
    # The loader's name must match the extension's PyInit_<name> symbol.
    loader = importlib.machinery.ExtensionFileLoader(EXTENSION_NAME, path)
    ext_spec = importlib.util.spec_from_file_location(EXTENSION_NAME, path, loader=loader)
    if ext_spec is None:
        raise TetrahedralizationError(f"cannot build an import spec for {path}")
    module = importlib.util.module_from_spec(ext_spec)
    try:
        loader.exec_module(module)
    except ImportError as exc:
        raise TetrahedralizationError(f"cannot load the fTetWild extension {path}: {exc}") from exc
    return module


def _validate_surface(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert a triangle surface mesh.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int, indices into ``vertices``

    Returns
    -------
    vertices : (n, 3) float64, C-contiguous
    faces : (m, 3) uint32, C-contiguous

    Raises
    ------
    ValueError
        On wrong shapes, non-finite coordinates, non-integer or out-of-range indices.
    """
    v, f = check_cells(vertices, faces, 3, "vertices", "faces", min_cells=4)
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])):
        raise ValueError("faces contain degenerate triangles (repeated vertex index)")
    return v, np.ascontiguousarray(f, dtype=np.uint32)


def signed_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume (q,) float64 of each tetrahedron (q, 4): the SDK's :func:`tet_volumes`.

    Positive when (b, c, d) is counter-clockwise seen from the side opposite ``a``.
    """
    return tet_volumes(vertices, np.asarray(tets, dtype=np.int64))


def _clean_tets(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orient tets positively, drop degenerate ones and unreferenced vertices.

    Parameters
    ----------
    vertices : (p, 3) float64
    tets : (q, 4) int

    Returns
    -------
    vertices : (p', 3) float64, only the referenced vertices
    tets : (q', 4) int64, every tet with signed volume > 0
    """
    tets = np.asarray(tets, dtype=np.int64).copy()
    vol = signed_volumes(vertices, tets)
    negative = vol < 0.0
    tets[negative, 2], tets[negative, 3] = tets[negative, 3].copy(), tets[negative, 2].copy()
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    tets = tets[np.abs(vol) > MIN_REL_TET_VOLUME * diag**3]
    tets = tets[main_face_component(tets, signed_volumes(vertices, tets))]
    used, inverse = np.unique(tets, return_inverse=True)
    return np.ascontiguousarray(vertices[used]), inverse.reshape(-1, 4).astype(np.int64)


def main_face_component(tets: np.ndarray, volumes: np.ndarray) -> np.ndarray:
    """``(q,) bool``: the tets of the face-connected component of largest volume.

    fTetWild sometimes leaves a few tets joined to the body by an edge or a
    vertex only. Each such tet adds zero-energy modes (a hinge about the edge)
    to the free-free problem, so only tets that share faces with the main body
    are kept; the dropped volume is within the envelope that the mass check
    of the pipeline bounds.

    Parameters
    ----------
    tets : (q, 4) int64
    volumes : (q,) float64
    """
    t = np.asarray(tets, dtype=np.int64)
    if t.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    faces = np.sort(t[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1)
    owner = np.repeat(np.arange(t.shape[0]), 4)
    _, face_id = np.unique(faces, axis=0, return_inverse=True)
    face_id = face_id.ravel()
    order = np.argsort(face_id, kind="stable")
    fid, own = face_id[order], owner[order]
    shared = fid[1:] == fid[:-1]
    graph = scipy.sparse.coo_matrix((np.ones(int(shared.sum())), (own[:-1][shared], own[1:][shared])),
                                    shape=(t.shape[0], t.shape[0]))
    n, label = scipy.sparse.csgraph.connected_components(graph, directed=False)
    if n == 1:
        return np.ones(t.shape[0], dtype=bool)
    return label == int(np.argmax(np.bincount(label, weights=np.abs(volumes))))


def thin_edge_length_fac(vertices: np.ndarray, edge_length_fac: float, thickness_fac: float) -> float:
    """The target edge (relative to the bounding-box diagonal) refined for slender solids.

    ``min(edge_length_fac, thickness_fac * t / D)`` with ``t`` the middle of
    the three axis-aligned extents of ``vertices`` (in the normalized frame:
    the width of a beam or a rod) and ``D`` the bounding-box diagonal. A
    slender beam then gets a tet edge below its width, which quadratic
    elements need to stay within 2 % of Timoshenko at L/h = 10 and 20
    (with one coarse tet along each width they reach 2-3 %); plates (one small extent) and chunky solids keep
    ``edge_length_fac``, where quadratic elements are already within about
    1 % (docs/physics.md).

    Parameters
    ----------
    vertices : (n, 3) float64
    edge_length_fac, thickness_fac : float, > 0

    Returns
    -------
    float, in (0, edge_length_fac]
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise ValueError(f"vertices must be (n, 3) with n > 0, got shape {v.shape}")
    if not (edge_length_fac > 0.0 and thickness_fac > 0.0):
        raise ValueError(f"edge_length_fac and thickness_fac must be > 0, got {edge_length_fac}, {thickness_fac}")
    extent = np.sort(np.ptp(v, axis=0))
    diag = float(np.linalg.norm(extent))
    if not diag > 0.0:
        raise ValueError("the vertices span no volume")
    return float(min(edge_length_fac, thickness_fac * float(extent[1]) / diag))


def tetrahedralize(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    edge_length_fac: float = 0.06,
    epsilon: float = 1e-3,
    optimize: bool = True,
    num_threads: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Fill a closed triangle surface mesh with tetrahedra (fTetWild).

    Parameters
    ----------
    vertices : (n, 3) float64
        Surface vertex positions.
    faces : (m, 3) int
        Triangles, indices into ``vertices``. fTetWild is robust to small
        defects, but the result is only meaningful for a closed surface.
    edge_length_fac : float, default 0.06
        Target tet edge length relative to the bounding-box diagonal, in (0, 1].
    epsilon : float, default 1e-3
        Envelope size: maximum distance of the output boundary from the input
        surface, relative to the bounding-box diagonal, in (0, 1).
    optimize : bool, default True
        Let fTetWild improve the tet quality (slower, better elements).
    num_threads : int, default 1
        fTetWild threads (>= 0; 0 uses all cores). 1 keeps the builder
        deterministic and polite when shapes are built in parallel processes.

    Returns
    -------
    tet_vertices : (p, 3) float64
        Vertices of the volumetric mesh, all referenced by at least one tet.
    tets : (q, 4) int64
        Tetrahedra, each with strictly positive signed volume
        (see :func:`signed_volumes`).

    Raises
    ------
    ValueError
        On malformed input or parameters.
    TetrahedralizationError
        If pytetwild is missing, the extension raises, or no valid tet is produced.
    """
    v, f = _validate_surface(vertices, faces)
    _check_parameters(edge_length_fac, epsilon, num_threads)
    tet_v, tet_t = _run_ftetwild(v, f, edge_length_fac, epsilon, optimize, num_threads)
    out_v, out_t = _clean_tets(tet_v, tet_t)
    if out_t.shape[0] == 0:
        raise TetrahedralizationError("fTetWild produced only degenerate (zero-volume) tetrahedra")
    return out_v, out_t


def _check_parameters(edge_length_fac, epsilon, num_threads) -> None:
    """ValueError naming the first parameter of :func:`tetrahedralize` out of its range."""
    if not 0.0 < edge_length_fac <= 1.0:
        raise ValueError(f"edge_length_fac must be in (0, 1], got {edge_length_fac!r}")
    if not 0.0 < epsilon < 1.0:
        raise ValueError(f"epsilon must be in (0, 1), got {epsilon!r}")
    if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 0:
        raise ValueError(f"num_threads must be an int >= 0, got {num_threads!r}")


def _run_ftetwild(v: np.ndarray, f: np.ndarray, edge_length_fac: float, epsilon: float, optimize: bool,
                  num_threads: int) -> tuple[np.ndarray, np.ndarray]:
    """fTetWild's raw output for a validated surface: vertices (p, 3) float64 and tets (q, 4), q > 0.

    Runs in a scratch directory (fTetWild writes files to the working
    directory). Raises TetrahedralizationError when the extension is missing
    or raises, or returns other shapes or no tetrahedra.
    """
    ext = _load_extension()
    try:
        with _in_scratch_directory():
            tet_v, tet_t = ext.tetrahedralize_mesh(
                v,
                f,
                bool(optimize),
                False,  # skip_simplify
                float(edge_length_fac),
                0.0,  # edge_length_abs: 0 means "use edge_length_r"
                float(epsilon),
                STOP_ENERGY,
                False,  # coarsen
                int(num_threads),
                NUM_OPT_ITER,
                LOG_LEVEL,
                True,  # quiet
                False,  # vtk_ordering
                False,  # disable_filtering
                np.zeros((0, 3), dtype=np.float64),
                np.zeros((0, 4), dtype=np.int32),
                np.zeros((0,), dtype=np.float64),
            )
    except (RuntimeError, ValueError, TypeError, MemoryError) as exc:
        raise TetrahedralizationError(f"fTetWild failed: {type(exc).__name__}: {exc}") from exc
    tet_v = np.asarray(tet_v, dtype=np.float64)
    tet_t = np.asarray(tet_t)
    if tet_v.ndim != 2 or tet_v.shape[1] != 3 or tet_t.ndim != 2 or tet_t.shape[1] != 4:
        raise TetrahedralizationError(
            f"fTetWild returned unexpected shapes {tet_v.shape}, {tet_t.shape}"
        )
    if tet_t.shape[0] == 0:
        raise TetrahedralizationError(
            "fTetWild produced no tetrahedra (is the surface closed and non-degenerate?)"
        )
    return tet_v, tet_t
