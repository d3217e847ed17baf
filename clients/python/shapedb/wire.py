"""Wire forms: typed arrays and descriptors, for JSON and msgpack alike.

An array travels as ``{"dtype", "shape", "data"}``: ``data`` is the C-order,
little-endian raw bytes (msgpack ``bin``) or their base64 text (JSON). Decoding
checks every field; nothing is ever unpickled.
"""

import base64
import binascii
import math

import numpy as np

from shapedb.errors import DescriptorError, WireError
from shapedb.geometry.descriptor import KINDS, Descriptor, Frame
from shapedb.geometry.frames import similarity_mask
from shapedb.geometry.grid import OCCUPANCY_RULES, check_grid, n_bytes, unpack
from shapedb.geometry.tolerances import GENUS_MAX, GRID_MAX, GRID_MIN

DTYPES = {"<f8": np.float64, "<f4": np.float32, "<i8": np.int64, "<i4": np.int32, "<u4": np.uint32, "|u1": np.uint8}
#: Largest array accepted on decode, in bytes, unless the caller sets another.
MAX_ARRAY_BYTES = 256 * 1024 * 1024
PROTOCOL = 1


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
    """numpy array from its typed-array form, checked.

    Parameters
    ----------
    obj : dict with "dtype", "shape", "data" (bytes or base64 str)
    name : str, used in error messages
    dtype : str, optional, required dtype code
    shape : tuple, optional, required shape (None entries match any size)
    """
    if not isinstance(obj, dict) or set(obj) != {"dtype", "shape", "data"}:
        raise WireError(f"{name} must be an object with exactly dtype, shape and data")
    code, shp, data = obj["dtype"], obj["shape"], obj["data"]
    if code not in DTYPES:
        raise WireError(f"{name}: dtype must be one of {sorted(DTYPES)}, got {code!r}")
    if dtype is not None and code != dtype:
        raise WireError(f"{name}: dtype must be {dtype}, got {code}")
    if (not isinstance(shp, list) or len(shp) > 4
            or not all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d < 2**40 for d in shp)):
        raise WireError(f"{name}: shape must be a list of at most 4 non-negative integers, got {shp!r}")
    if shape is not None and (len(shape) != len(shp) or any(e is not None and e != d for e, d in zip(shape, shp))):
        raise WireError(f"{name}: shape must be {tuple('n' if e is None else e for e in shape)}, got {tuple(shp)}")
    if isinstance(data, str):
        try:
            data = base64.b64decode(data, validate=True)
        except (binascii.Error, ValueError):
            raise WireError(f"{name}: data is not valid base64") from None
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError(f"{name}: data must be bytes or base64 text")
    itemsize = np.dtype(DTYPES[code]).itemsize
    expected = math.prod(shp) * itemsize
    if expected > max_bytes:
        raise WireError(f"{name}: shape {tuple(shp)} needs {expected} bytes, over the limit of {max_bytes}")
    if len(data) != expected:
        raise WireError(f"{name}: data has {len(data)} bytes, shape {tuple(shp)} of {code} needs {expected}")
    return np.frombuffer(bytes(data), dtype=np.dtype(code)).reshape(shp).astype(DTYPES[code])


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


def _number(obj, key, positive=False):
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v <= 0):
        raise DescriptorError(f"{key} must be a finite{' positive' if positive else ''} number, got {v!r}")
    return float(v)


def _vector3(obj, key):
    v = obj.get(key)
    if not isinstance(v, list) or len(v) != 3:
        raise DescriptorError(f"{key} must be a list of 3 numbers")
    return np.array([_number({key: x}, key) for x in v])


def descriptor_from_wire(obj, max_frames=16):
    """Descriptor from its wire dict, fully validated.

    Raises
    ------
    DescriptorError, WireError
    """
    fast = _descriptor_fast(obj, max_frames)
    return fast if fast is not None else _descriptor_checked(obj, max_frames)


def _descriptor_checked(obj, max_frames):
    """The checked decoding: every field validated, typed errors with clear messages."""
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
    volume, scale = _number(obj, "volume", True), _number(obj, "scale", True)
    center, moments = _vector3(obj, "center"), _vector3(obj, "moments")
    if np.any(moments < 0) or np.any(np.diff(moments) < 0):
        raise DescriptorError("moments must be non-negative and sorted ascending")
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


# ---------------------------------------------------------------- fast path
# Well-formed descriptors from the wire (the service's hot path) are decoded
# with one numpy pass over all frames. The fast path only ever *accepts*; any
# doubt falls through to the checked path, so every error is the checked
# path's, with its type, code and message (tests/sdk/test_wire.py checks parity).

_ARRAY_KEYS = frozenset(("dtype", "shape", "data"))
#: Set bits of each byte value (numpy < 2 has no ``np.bitwise_count``).
_POPCOUNT8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.int64)


def _raw(obj, code: str, shape: list, nbytes: int) -> bytes | None:
    """The raw bytes of a typed array of exactly ``code`` and ``shape`` (``nbytes`` long), else None."""
    if type(obj) is not dict or len(obj) != 3 or obj.get("dtype") != code or obj.get("shape") != shape:
        return None
    shp = obj["shape"]
    if type(shp) is not list or any(type(d) is not int for d in shp):  # == also admits 2.0 or True
        return None
    data = obj.get("data")
    if type(data) is str:
        data = base64.b64decode(data, validate=True)  # binascii.Error -> the SDK reports it
    elif type(data) is not bytes:
        return None
    return data if len(data) == nbytes else None


def _finite_number(v, positive: bool = False) -> bool:
    return type(v) in (int, float) and math.isfinite(v) and (not positive or v > 0)


def _descriptor_fast(obj, max_frames) -> Descriptor | None:
    """The descriptor of a wire dict that the checked path accepts, or None.

    Same checks as the checked path of :func:`descriptor_from_wire` (at least as
    strict: exact Python types, raw ``bytes`` or base64 ``str`` data), done
    once over all frames with numpy, and an equal :class:`Descriptor` (same
    values, dtypes and shapes; the frames' arrays are views of one stacked,
    writable array per field). None means "not shown valid here": the checked
    path then builds it or raises its typed error.
    """
    try:
        return _decode_fast_unguarded(obj, max_frames)
    except (binascii.Error, ValueError, TypeError, KeyError, OverflowError):
        return None  # unusual input: the checked path below judges it and raises its typed error


def _decode_fast_unguarded(obj, max_frames) -> Descriptor | None:
    if type(obj) is not dict:
        return None
    kind, occ, grid = obj.get("kind"), obj.get("occupancy", "surface"), obj.get("grid")
    if (type(obj.get("protocol")) is not int or obj["protocol"] != PROTOCOL or kind not in KINDS
            or occ not in OCCUPANCY_RULES or type(grid) is not int or not GRID_MIN <= grid <= GRID_MAX):
        return None
    volume, scale = obj.get("volume"), obj.get("scale")
    center, moments = obj.get("center"), obj.get("moments")
    if not (_finite_number(volume, True) and _finite_number(scale, True)):
        return None
    for v in (center, moments):
        if type(v) is not list or len(v) != 3 or not all(_finite_number(x) for x in v):
            return None
    m0, m1, m2 = (float(x) for x in moments)
    if not 0.0 <= m0 <= m1 <= m2:
        return None
    center = np.array([float(x) for x in center])
    moments = np.array([m0, m1, m2])
    inertia = genus = None
    if "inertia" in obj:
        j = _raw(obj["inertia"], "<f8", [3, 3], 72)
        if j is None:
            return None
        inertia = np.frombuffer(j, dtype="<f8").reshape(3, 3).astype(np.float64)
        if not (np.isfinite(inertia).all() and np.array_equal(inertia, inertia.T)):
            return None
    if "genus" in obj:
        genus = obj["genus"]
        if type(genus) is not int or not 0 <= genus <= GENUS_MAX:
            return None
    flags = obj.get("flags", {})
    frames_in = obj.get("frames")
    if type(flags) is not dict or type(frames_in) is not list or not 1 <= len(frames_in) <= max_frames:
        return None
    n = len(frames_in)
    cells = grid ** 3
    nb = (cells + 7) // 8
    shape_t, shape_b = [4, 4], [nb]
    t_raw, b_raw = [], []
    voxel = kind != "moment"
    for fr in frames_in:
        if type(fr) is not dict:
            return None
        t = _raw(fr.get("T"), "<f8", shape_t, 128)
        if t is None:
            return None
        t_raw.append(t)
        if voxel:
            b = _raw(fr.get("bits"), "|u1", shape_b, nb)
            if b is None:
                return None
            b_raw.append(b)
    ts = np.frombuffer(b"".join(t_raw), dtype="<f8").reshape(n, 4, 4).astype(np.float64)
    if not np.isfinite(ts).all() or not similarity_mask(ts).all():
        return None
    if not voxel:
        frames = tuple(Frame(ts[i]) for i in range(n))
        return Descriptor(kind, grid, occ, float(volume), center, float(scale), moments, frames, dict(flags),
                          inertia, genus)
    pad = (0xFF << (cells % 8)) & 0xFF if cells % 8 else 0
    if pad and any(b[-1] & pad for b in b_raw):
        return None
    bits = np.frombuffer(b"".join(b_raw), dtype=np.uint8).reshape(n, nb).copy()
    counts = _POPCOUNT8[bits].sum(axis=1).tolist()  # no padding bits: the occupied cells
    if not all(counts):
        return None
    cents = [None] * n
    if kind == "improved_voxel":
        c_raw = []
        for fr, a in zip(frames_in, counts):
            c = _raw(fr.get("centroids"), "<f8", [a, 3], 24 * a)
            if c is None:
                return None
            c_raw.append(c)
        allc = np.frombuffer(b"".join(c_raw), dtype="<f8").reshape(-1, 3).astype(np.float64)
        # min and max propagate NaN (then both comparisons fail); +-inf fails the range.
        if not (allc.min() >= 0.0 and allc.max() <= 1.0):
            return None
        cents, o = [], 0
        for a in counts:
            cents.append(allc[o:o + a])
            o += a
    frames = tuple(map(Frame, ts, bits, cents))  # iterating the stacks yields the per-frame views
    return Descriptor(kind, grid, occ, float(volume), center, float(scale), moments, frames, dict(flags), inertia,
                      genus)
