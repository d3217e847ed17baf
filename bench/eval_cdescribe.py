"""Time the C client's descriptor (``clients/c``, ``shapedb_describe``) through ctypes.

Optional: used when a built ``libshapedb.so`` is found (``$SHAPEDB_C_LIB``,
else ``clients/c/build/libshapedb.so``). A game engine embeds the C client,
so its describe time, not the Python SDK's, is the client-side cost of a
lookup there. Each timing also checks that the C descriptor's canonical
occupancy bits equal the Python SDK's.
"""

from __future__ import annotations

import ctypes
import os
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _Frame(ctypes.Structure):
    _fields_ = [("T", ctypes.c_double * 16), ("bits", ctypes.POINTER(ctypes.c_uint8)),
                ("n_occupied", ctypes.c_size_t), ("centroids", ctypes.POINTER(ctypes.c_double))]


class _Descriptor(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int), ("grid", ctypes.c_int), ("occupancy", ctypes.c_int),
                ("volume", ctypes.c_double), ("center", ctypes.c_double * 3), ("scale", ctypes.c_double),
                ("moments", ctypes.c_double * 3), ("closed", ctypes.c_int), ("hull_fallback", ctypes.c_int),
                ("inverted", ctypes.c_int), ("degenerate", ctypes.c_int), ("n_frames", ctypes.c_size_t),
                ("frames", ctypes.POINTER(_Frame))]


def library_path():
    """Path of a built C client library, or None."""
    p = os.environ.get("SHAPEDB_C_LIB") or os.path.join(REPO, "clients", "c", "build", "libshapedb.so")
    return p if os.path.isfile(p) else None


class CDescribe:
    """ctypes wrapper of ``shapedb_describe`` with default options (improved voxel, grid 10, surface)."""

    def __init__(self, path):
        self.lib = ctypes.CDLL(path)
        self.lib.shapedb_ctx_new.restype = ctypes.c_void_p
        self.lib.shapedb_ctx_new.argtypes = [ctypes.c_char_p]
        self.lib.shapedb_ctx_free.argtypes = [ctypes.c_void_p]
        self.lib.shapedb_describe.restype = ctypes.c_int
        self.lib.shapedb_describe.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                                              ctypes.c_size_t, ctypes.c_void_p,
                                              ctypes.POINTER(ctypes.POINTER(_Descriptor))]
        self.lib.shapedb_descriptor_free.argtypes = [ctypes.POINTER(_Descriptor)]
        self.lib.shapedb_grid_bytes.restype = ctypes.c_size_t
        self.lib.shapedb_grid_bytes.argtypes = [ctypes.c_int]
        self.ctx = self.lib.shapedb_ctx_new(b"http://127.0.0.1:9")
        if not self.ctx:
            raise OSError(f"shapedb_ctx_new failed in {path}")

    def close(self):
        if self.ctx:
            self.lib.shapedb_ctx_free(self.ctx)
            self.ctx = None

    def describe(self, vertices, faces):
        """(status int, canonical bits (B,) uint8 or None, n_frames int)."""
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        out = ctypes.POINTER(_Descriptor)()
        st = self.lib.shapedb_describe(self.ctx, v.ctypes.data, len(v), f.ctypes.data, len(f), None,
                                       ctypes.byref(out))
        if st != 0:
            return int(st), None, 0
        d = out.contents
        nb = int(self.lib.shapedb_grid_bytes(d.grid))
        bits = np.ctypeslib.as_array(d.frames[0].bits, shape=(nb,)).copy()
        n = int(d.n_frames)
        self.lib.shapedb_descriptor_free(out)
        return 0, bits, n

    def time(self, vertices, faces, repeats=3):
        """Median seconds of one describe, and its (status, bits, n_frames)."""
        times, res = [], None
        for _ in range(repeats):
            t = time.perf_counter()
            res = self.describe(vertices, faces)
            times.append(time.perf_counter() - t)
        return float(np.median(times)), res
