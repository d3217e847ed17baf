"""The database on disk (docs/database.md): layout, reader, writer, checks, errors.

The one owner of the on-disk format. The builder writes through
:class:`DatabaseWriter`; the service, ``shapedb inspect`` and ``shapedb verify``
read through :class:`DatabaseReader`. This package imports the SDK
(``shapedb``) only, never the builder or the service.
"""

from store.errors import (
    BuildMismatchError,
    CorruptDatabaseError,
    DatabaseError,
    EntryNotFoundError,
    IncompleteDatabaseError,
    PayloadCorruptError,
    UnsupportedFormatError,
    WriterError,
)
from store.layout import FORMAT_VERSION, decode_id, encode_id
from store.reader import DatabaseReader
from store.writer import DatabaseWriter

__all__ = ["FORMAT_VERSION", "decode_id", "encode_id", "DatabaseReader", "DatabaseWriter", "DatabaseError",
           "CorruptDatabaseError", "EntryNotFoundError", "IncompleteDatabaseError", "PayloadCorruptError",
           "UnsupportedFormatError",
           "BuildMismatchError", "WriterError"]
