"""Typed errors of the search index.

Both are ``ValueError`` subclasses (bad input, not a server fault) and
``ShapedbError`` subclasses with a stable ``code``, so the service can map
them to a 422 in the same place as the SDK's errors.
"""

from __future__ import annotations

from shapedb.errors import ShapedbError


class IndexBuildError(ShapedbError, ValueError):
    """The database arrays given to an index constructor are malformed."""

    code = "index_build"


class IndexQueryError(ShapedbError, ValueError):
    """A query (descriptor frames, ``k``, ``mode``, ``radius``) is malformed."""

    code = "index_query"
