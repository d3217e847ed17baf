"""The database on disk: layout constants and the read-only reader.

The builder's writer (``builder/writer.py``) uses the same layout.
"""

from service.store.errors import (
    CorruptDatabaseError,
    DatabaseError,
    EntryNotFoundError,
    IncompleteDatabaseError,
    UnsupportedFormatError,
)
from service.store.layout import FORMAT_VERSION, decode_id, encode_id
from service.store.reader import DatabaseReader

__all__ = ["FORMAT_VERSION", "decode_id", "encode_id", "DatabaseReader", "DatabaseError",
           "CorruptDatabaseError", "EntryNotFoundError", "IncompleteDatabaseError", "UnsupportedFormatError"]
