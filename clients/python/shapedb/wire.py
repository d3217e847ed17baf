"""Wire forms: typed arrays and descriptors, for JSON and msgpack alike.

An array travels as ``{"dtype", "shape", "data"}``: ``data`` is the C-order,
little-endian raw bytes (msgpack ``bin``) or their base64 text (JSON). Decoding
checks every field; nothing is ever unpickled.

:data:`DESCRIPTOR_FIELDS` and :data:`FRAME_FIELDS` are the one list of the
descriptor's wire fields. Everything else that reads or writes a descriptor
is checked against them: this module's encoder and decoder
(tests/sdk/test_wire.py) and the service's compiled match path
(service/fastpath/_fastmatch.c, tests/service/test_fastmatch.py). docs/api.md,
"Changing the wire", lists every place a change must reach.
"""

import base64
import binascii
import math
from typing import NamedTuple

import numpy as np

from shapedb.errors import DescriptorError, WireError
from shapedb.geometry.descriptor import KINDS, Descriptor, Frame
from shapedb.geometry.frames import similarity_mask
from shapedb.geometry.grid import OCCUPANCY_RULES, check_grid, n_bytes, unpack
from shapedb.geometry.tolerances import (
    COORD_MAX,
    EXTENT_MIN,
    GENUS_MAX,
    GRID_MAX,
    GRID_MIN,
    MAX_FRAMES,
    SIMILARITY_TOL,
    VOLUME_MIN_REL,
)

DTYPES = {"<f8": np.float64, "<f4": np.float32, "<i8": np.int64, "<i4": np.int32, "<u4": np.uint32, "|u1": np.uint8}
#: Largest array accepted on decode, in bytes, unless the caller sets another.
MAX_ARRAY_BYTES = 256 * 1024 * 1024
PROTOCOL = 1

#: The admissible closed range of each number of a descriptor: what a mesh the SDK
#: accepts can give (docs/descriptors.md, sections 1 and 5). Its coordinates lie within
#: +-COORD_MAX, so its volume is at most (2 COORD_MAX)^3 and its centre within +-COORD_MAX;
#: its largest side is at least EXTENT_MIN and its volume above VOLUME_MIN_REL times its
#: diagonal cubed, so the volume is above VOLUME_MIN_REL EXTENT_MIN^3 and the moments of its
#: unit-volume copy (diagonal below VOLUME_MIN_REL^(-1/3)) below VOLUME_MIN_REL^(-2/3). The
#: scale L = V^(1/3) is computed from the volume's bounds as normalization computes it. Within
#: these, whatever the service derives (the inertia L^7 M^T diag(l) M, physics scaled by L^5)
#: stays finite.
VOLUME_RANGE = (VOLUME_MIN_REL * EXTENT_MIN**3, (2.0 * COORD_MAX) ** 3)
SCALE_RANGE = tuple(1.0 / v ** (-1.0 / 3.0) for v in VOLUME_RANGE)
CENTER_RANGE = (-COORD_MAX, COORD_MAX)
MOMENT_RANGE = (0.0, VOLUME_MIN_REL ** (-2.0 / 3.0))
#: A frame's T maps the query's frame onto the normalized one, x -> R (x - c) / L: its rows'
#: squared norm s2 is 1 / L^2 (s2 L^2 within SIMILARITY_TOL of 1), and the query frame's
#: origin lands at T[:3, 3] = -R c / L, each coordinate within sqrt(3) COORD_MAX / L (this
#: bound on |T[i, 3]| L, with the tolerance). Both keep T's inverse and the inertia finite.
FRAME_ORIGIN_MAX = 3.0**0.5 * COORD_MAX * (1.0 + SIMILARITY_TOL)


def _range(r):
    """``[lo, hi]``, each as the shortest text that reads back as the same float."""
    return f"[{float(r[0])!r}, {float(r[1])!r}]"


class WireField(NamedTuple):
    """One field of a descriptor's wire form (docs/descriptors.md, section 5)."""

    name: str
    form: str  #: its value on the wire
    required: bool  #: whether every descriptor (every frame) must carry it


#: The descriptor's fields, in the order :func:`descriptor_to_wire` writes them.
DESCRIPTOR_FIELDS = (
    WireField("protocol", f"int, {PROTOCOL}", True),
    WireField("kind", "str, one of KINDS", True),
    WireField("grid", f"int in [{GRID_MIN}, {GRID_MAX}]", True),
    WireField("occupancy", "str, one of OCCUPANCY_RULES; absent: surface", False),
    WireField("volume", f"number in VOLUME_RANGE {_range(VOLUME_RANGE)}", True),
    WireField("center", f"list of 3 numbers in CENTER_RANGE {_range(CENTER_RANGE)}", True),
    WireField("scale", f"number in SCALE_RANGE {_range(SCALE_RANGE)}", True),
    WireField("moments", f"list of 3 numbers in MOMENT_RANGE {_range(MOMENT_RANGE)}, m0 <= m1 <= m2", True),
    WireField("inertia", "typed array <f8 (3, 3), finite and symmetric; absent: implied by the moments", False),
    WireField("genus", f"int in [0, {GENUS_MAX}]; absent: unknown", False),
    WireField("flags", "map; absent: {}", False),
    WireField("frames", f"list of 1 to {MAX_FRAMES} frames (FRAME_FIELDS)", True),
)
#: A frame's fields: T in every frame, bits for the voxel kinds, centroids for improved_voxel only.
FRAME_FIELDS = (
    WireField("T", "typed array <f8 (4, 4), finite, a similarity scaling by 1 / scale, |T[i, 3]| scale <= "
                   "FRAME_ORIGIN_MAX", True),
    WireField("bits", "typed array |u1 (n_bytes(grid),), padding bits clear, a cell set (voxel kinds)", False),
    WireField("centroids", "typed array <f8 (count, 3) in [0, 1], count = cells set (improved_voxel)", False),
)


def encode_array(arr, binary=True):
    """Typed-array form of a numpy array; ``binary=False`` gives base64 text for JSON."""
    a = np.ascontiguousarray(arr)
    dt = a.dtype.newbyteorder("<") if a.dtype.byteorder not in ("|", "<", "=") else a.dtype
    a = a.astype(dt, copy=False)
    code = dt.str if dt.str in DTYPES else None
    if code is None:
        raise WireError(f"dtype {a.dtype} has no wire form; use one of {sorted(DTYPES)}")
    raw = a.tobytes()
    return {"dtype": code, "shape": list(a.shape), "data": raw if binary else base64.b64encode(raw).decode("ascii")}


def decode_array(obj, name="array", dtype=None, shape=None, max_bytes=MAX_ARRAY_BYTES):
    """numpy array from its typed-array form, or from nested lists when ``dtype`` is given, checked.

    Parameters
    ----------
    obj : dict with "dtype", "shape", "data" (bytes or base64 str); or, when
        ``dtype`` is given, nested lists of numbers (JSON's plain form, docs/api.md "Arrays")
    name : str, used in error messages
    dtype : str, optional, required dtype code
    shape : tuple, optional, required shape (None entries match any size)
    """
    if isinstance(obj, list) and dtype is not None:
        return _from_lists(obj, name, dtype, shape, max_bytes)
    if not isinstance(obj, dict) or len(obj) != 3 or "dtype" not in obj or "shape" not in obj or "data" not in obj:
        raise WireError(f"{name} must be an object with exactly dtype, shape and data"
                        + (" or nested lists of numbers" if dtype is not None else ""))
    code, shp, data = obj["dtype"], obj["shape"], obj["data"]
    if code not in DTYPES:
        raise WireError(f"{name}: dtype must be one of {sorted(DTYPES)}, got {code!r}")
    if dtype is not None and code != dtype:
        raise WireError(f"{name}: dtype must be {dtype}, got {code}")
    if not isinstance(shp, list) or len(shp) > 4 or not _dims_ok(shp):
        raise WireError(f"{name}: shape must be a list of at most 4 non-negative integers, got {shp!r}")
    if shape is not None and not _shape_matches(shape, shp):
        raise _shape_error(name, shape, shp)
    if isinstance(data, str):
        try:
            data = base64.b64decode(data, validate=True)
        except (binascii.Error, ValueError):
            raise WireError(f"{name}: data is not valid base64") from None
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError(f"{name}: data must be bytes or base64 text")
    expected = math.prod(shp) * _ITEMSIZE[code]
    if expected > max_bytes:
        raise WireError(f"{name}: shape {tuple(shp)} needs {expected} bytes, over the limit of {max_bytes}")
    if len(data) != expected:
        raise WireError(f"{name}: data has {len(data)} bytes, shape {tuple(shp)} of {code} needs {expected}")
    return np.frombuffer(bytes(data), dtype=_WIRE_DTYPE[code]).reshape(shp).astype(DTYPES[code])


_WIRE_DTYPE = {code: np.dtype(code) for code in DTYPES}
_ITEMSIZE = {code: dt.itemsize for code, dt in _WIRE_DTYPE.items()}


def _shape_matches(shape: tuple, got: list) -> bool:
    """``got`` has ``shape``'s rank and its sizes where ``shape`` gives one (None: any)."""
    if len(shape) != len(got):
        return False
    for e, d in zip(shape, got):
        if e is not None and e != d:
            return False
    return True


def _dims_ok(shp: list) -> bool:
    """Every dimension an int (not a bool) in [0, 2**40)."""
    for d in shp:
        if type(d) is not int or not 0 <= d < 2**40:
            return False
    return True


def _shape_error(name, shape, got):
    return WireError(f"{name}: shape must be {tuple('n' if e is None else e for e in shape)}, got {tuple(got)}")


def _from_lists(obj, name, code, shape, max_bytes):
    """The array of dtype ``code`` that nested lists of numbers ``obj`` hold (see :func:`decode_array`).

    Every element must be an int or a float (not a bool, not a string; ints
    only for an integer dtype) and fit the dtype; the lists must nest evenly.
    """
    if code not in DTYPES:
        raise WireError(f"{name}: dtype must be one of {sorted(DTYPES)}, got {code!r}")
    target = np.dtype(DTYPES[code])
    try:
        arr = np.array(obj, dtype=object)
    except (ValueError, RecursionError):
        raise WireError(f"{name}: nested lists of uneven lengths") from None
    if arr.ndim > 4:
        raise WireError(f"{name}: at most 4 nested levels, got {arr.ndim}")
    if shape is not None and (arr.ndim != len(shape) or any(e is not None and e != d
                                                            for e, d in zip(shape, arr.shape))):
        raise _shape_error(name, shape, arr.shape)
    if arr.size * target.itemsize > max_bytes:
        raise WireError(f"{name}: shape {arr.shape} needs {arr.size * target.itemsize} bytes, over the limit of "
                        f"{max_bytes}")
    numbers = (int, float) if target.kind == "f" else (int,)
    if not all(type(x) in numbers for x in arr.flat):
        raise WireError(f"{name}: nested lists of {'numbers' if target.kind == 'f' else 'integers'} "
                        "of even lengths expected")
    if arr.size:
        info = np.finfo(target) if target.kind == "f" else np.iinfo(target)
        kind = float if target.kind == "f" else int  # Python numbers compare exactly, without warnings
        try:
            if min(arr.flat) < kind(info.min) or max(arr.flat) > kind(info.max):
                raise OverflowError
            return arr.astype(target)
        except OverflowError:  # also float() of an int beyond float64
            raise WireError(f"{name}: a value is out of the range of {code}") from None
    return arr.astype(target)


def _finite(arr, name):
    if not np.all(np.isfinite(arr)):
        raise DescriptorError(f"{name} holds NaN or infinite values")
    return arr


def descriptor_to_wire(desc: Descriptor, binary=True):
    """The wire dict of a descriptor (docs/descriptors.md, section 5)."""
    frames = []
    for f in desc.frames:
        item = {"T": encode_array(f.T, binary)}
        if f.bits is not None:
            item["bits"] = encode_array(f.bits, binary)
        if f.centroids is not None:
            item["centroids"] = encode_array(f.centroids, binary)
        frames.append(item)
    out = {
        "protocol": PROTOCOL,
        "kind": desc.kind,
        "grid": desc.grid,
        "occupancy": desc.occupancy,
        "volume": float(desc.volume),
        "center": [float(x) for x in desc.center],
        "scale": float(desc.scale),
        "moments": [float(x) for x in desc.moments],
    }
    if desc.inertia is not None:
        out["inertia"] = encode_array(np.asarray(desc.inertia, dtype=np.float64), binary)
    if desc.genus is not None:
        out["genus"] = int(desc.genus)
    out["flags"] = dict(desc.flags)
    out["frames"] = frames
    return out


def _inertia(obj):
    """The optional exact inertia (3, 3) float64 of a wire dict, or None: finite and exactly symmetric."""
    if "inertia" not in obj:
        return None
    j = _finite(decode_array(obj["inertia"], "inertia", "<f8", (3, 3)), "inertia")
    if not np.array_equal(j, j.T):
        raise DescriptorError("inertia must be a symmetric (3, 3) tensor")
    return j


def _genus(obj):
    """The optional genus (int) of a wire dict, or None (unknown)."""
    if "genus" not in obj:
        return None
    g = obj["genus"]
    if type(g) is not int or not 0 <= g <= GENUS_MAX:
        raise DescriptorError(f"genus must be an integer in [0, {GENUS_MAX}] (omit it when unknown), got {g!r}")
    return g


def _number(obj, key, bounds):
    """The number ``obj[key]`` (an int or a float, not a bool) as a float in the closed range ``bounds``."""
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not bounds[0] <= v <= bounds[1]:  # NaN fails
        raise DescriptorError(f"{key} must be a number in {_range(bounds)}, got {v!r}")
    return float(v)


def _vector3(obj, key, bounds):
    v = obj.get(key)
    if not isinstance(v, list) or len(v) != 3:
        raise DescriptorError(f"{key} must be a list of 3 numbers")
    return np.array([_number({key: x}, key, bounds) for x in v])


def _frame_in_range(T, scale, i):
    """DescriptorError unless the similarity T ((4, 4) float64) of frame i scales by 1 / ``scale`` and
    moves the origin within FRAME_ORIGIN_MAX / ``scale`` (:data:`FRAME_ORIGIN_MAX`; the C path
    evaluates the same IEEE operations)."""
    (a0, a1, a2, b0), (_, _, _, b1), (_, _, _, b2) = T[:3].tolist()
    s2 = a0 * a0 + a1 * a1 + a2 * a2
    if not abs(s2 * (scale * scale) - 1.0) <= SIMILARITY_TOL:
        raise DescriptorError(f"frames[{i}].T must scale by 1 / scale: the squared norm of its rows times "
                              f"scale^2 is {s2 * (scale * scale)!r}, not 1 within SIMILARITY_TOL")
    if not max(abs(b0), abs(b1), abs(b2)) * scale <= FRAME_ORIGIN_MAX:
        raise DescriptorError(f"frames[{i}].T moves the origin beyond sqrt(3) COORD_MAX / scale")


def descriptor_from_wire(obj, max_frames=MAX_FRAMES):
    """Descriptor from its wire dict (:data:`DESCRIPTOR_FIELDS`), every field validated.

    Raises
    ------
    DescriptorError, WireError
        naming the first field found invalid, frame by frame.
    """
    if not isinstance(obj, dict):
        raise DescriptorError("a descriptor must be an object")
    if type(obj.get("protocol")) is not int or obj.get("protocol") != PROTOCOL:
        raise DescriptorError(f"protocol must be {PROTOCOL}, got {obj.get('protocol')!r}")
    kind, occ = obj.get("kind"), obj.get("occupancy", "surface")
    if kind not in KINDS:
        raise DescriptorError(f"kind must be one of {KINDS}, got {kind!r}")
    if occ not in OCCUPANCY_RULES:
        raise DescriptorError(f"occupancy must be one of {OCCUPANCY_RULES}, got {occ!r}")
    grid = check_grid(obj.get("grid"))
    volume, scale = _number(obj, "volume", VOLUME_RANGE), _number(obj, "scale", SCALE_RANGE)
    center, moments = _vector3(obj, "center", CENTER_RANGE), _vector3(obj, "moments", MOMENT_RANGE)
    if np.any(np.diff(moments) < 0):
        raise DescriptorError("moments must be sorted ascending")
    frames_in = obj.get("frames")
    if not isinstance(frames_in, list) or not 1 <= len(frames_in) <= max_frames:
        raise DescriptorError(f"frames must be a list of 1 to {max_frames} frames")
    frames = []
    nb = n_bytes(grid)
    for i, fr in enumerate(frames_in):
        if not isinstance(fr, dict) or "T" not in fr:
            raise DescriptorError(f"frames[{i}] must be an object with T")
        T = _finite(decode_array(fr["T"], f"frames[{i}].T", "<f8", (4, 4)), f"frames[{i}].T")
        if not similarity_mask(T[None])[0]:
            raise DescriptorError(f"frames[{i}].T is not a similarity: the rows of its 3x3 block must be "
                                  f"orthogonal and of equal nonzero norm, its last row 0 0 0 1")
        _frame_in_range(T, scale, i)
        bits = cent = None
        if kind != "moment":
            if "bits" not in fr:
                raise DescriptorError(f"frames[{i}].bits is required for kind {kind}")
            bits = decode_array(fr["bits"], f"frames[{i}].bits", "|u1", (nb,))
            count = int(unpack(bits, grid).sum())
            if count == 0:
                raise DescriptorError(f"frames[{i}].bits has no occupied cell")
            if nb * 8 > grid**3 and np.unpackbits(bits, bitorder="little")[grid**3:].any():
                raise DescriptorError(f"frames[{i}].bits has padding bits set")
            if kind == "improved_voxel":
                if "centroids" not in fr:
                    raise DescriptorError(f"frames[{i}].centroids is required for kind improved_voxel")
                cent = _finite(decode_array(fr["centroids"], f"frames[{i}].centroids", "<f8", (count, 3)),
                               f"frames[{i}].centroids")
                if np.any(cent < 0) or np.any(cent > 1):
                    raise DescriptorError(f"frames[{i}].centroids must lie in [0, 1]")
        frames.append(Frame(T, bits, cent))
    flags = obj.get("flags", {})
    if not isinstance(flags, dict):
        raise DescriptorError("flags must be an object")
    return Descriptor(kind, grid, occ, volume, center, scale, moments, tuple(frames), dict(flags), _inertia(obj),
                      _genus(obj))
