"""shapedb SDK: the geometry protocol and the HTTP client.

The geometry protocol (``shapedb.geometry``) is specified in
``docs/descriptors.md``; it depends on numpy only.
"""

from shapedb.errors import ShapedbError

__version__ = "0.1.0"
PROTOCOL_VERSION = 1

__all__ = ["ShapedbError", "PROTOCOL_VERSION", "__version__", "Client", "AsyncClient", "MatchResult", "Physics"]

_LAZY = {"Client": "shapedb.client", "AsyncClient": "shapedb.client", "MatchResult": "shapedb.results",
         "Physics": "shapedb.payload"}


def __getattr__(name: str) -> object:
    """Import the HTTP client lazily: the geometry protocol needs numpy only."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'shapedb' has no attribute {name!r}")
