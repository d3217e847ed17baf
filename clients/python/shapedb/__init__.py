"""shapedb SDK: the geometry protocol and the HTTP client.

The geometry protocol (``shapedb.geometry``) is specified in
``docs/descriptors.md``; it depends on numpy only.
"""

from shapedb.errors import ShapedbError

__version__ = "0.1.0"
PROTOCOL_VERSION = 1

__all__ = ["ShapedbError", "PROTOCOL_VERSION", "__version__"]
