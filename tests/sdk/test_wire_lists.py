"""shapedb.wire.decode_array reads nested lists (JSON's plain form) as it reads typed arrays.

Reference: the typed array of the same values (``encode_array``), decoded.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from shapedb.errors import WireError
from shapedb.wire import DTYPES, decode_array, encode_array

RNG = np.random.default_rng(5)


@pytest.mark.parametrize("code", sorted(DTYPES))
@pytest.mark.parametrize("shape", [(4, 4), (3,), (0,), (2, 3, 2)])
def test_lists_equal_the_typed_array(code, shape):
    dt = np.dtype(DTYPES[code])
    if dt.kind == "f":
        a = (RNG.normal(size=shape) * 1e3).astype(dt)
    else:
        a = RNG.integers(np.iinfo(dt).min, np.iinfo(dt).max, size=shape, endpoint=True, dtype=dt)
    typed = decode_array(encode_array(a), "a", code, shape)
    plain = decode_array(a.tolist(), "a", code, tuple(None if i == 0 else n for i, n in enumerate(shape)))
    assert plain.dtype == typed.dtype and plain.shape == typed.shape
    assert np.array_equal(plain, typed)
    assert plain.tobytes() == typed.tobytes()


@pytest.mark.parametrize("value,code,msg", [
    ([[1.0, 2.0], [3.0]], "<f8", "even lengths"),
    ([[1.0, 2.0], 3.0], "<f8", "even lengths"),
    ([1.0, True], "<f8", "numbers"),
    ([1.0, "2"], "<f8", "numbers"),
    ([1.0, None], "<f8", "numbers"),
    ([1, 2.0], "<i8", "integers"),
    ([10**400], "<f8", "range"),
    ([-(10**400)], "<f8", "range"),
    ([1e39], "<f4", "range"),
    ([256], "|u1", "range"),
    ([-1], "<u4", "range"),
    ([2**63], "<i8", "range"),
    ([[[[[1.0]]]]], "<f8", "4 nested levels"),
])
def test_bad_lists_are_refused(value, code, msg):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(WireError, match=msg):
            decode_array(value, "a", code)


def test_shape_and_dtype_are_still_required():
    with pytest.raises(WireError, match=r"shape must be \(4, 4\)"):
        decode_array([[1.0] * 4] * 3, "T", "<f8", (4, 4))
    with pytest.raises(WireError, match="exactly dtype, shape and data"):
        decode_array([1.0, 2.0], "a")  # without a dtype only the typed form says what the values are


def test_size_limit_applies_to_lists():
    with pytest.raises(WireError, match="over the limit"):
        decode_array([[0.0, 0.0, 0.0]] * 100, "v", "<f8", (None, 3), max_bytes=2399)
    assert decode_array([[0.0, 0.0, 0.0]] * 100, "v", "<f8", (None, 3), max_bytes=2400).shape == (100, 3)
