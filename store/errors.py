"""Typed errors of the storage layer (reading and writing a database)."""

from shapedb.errors import ShapedbError


class DatabaseError(ShapedbError):
    code = "database_error"


class CorruptDatabaseError(DatabaseError):
    code = "database_corrupt"


class UnsupportedFormatError(DatabaseError):
    """A database of another on-disk format version (docs/database.md): rebuild it."""

    code = "database_format"


class IncompleteDatabaseError(DatabaseError):
    code = "database_incomplete"


class EntryNotFoundError(DatabaseError, KeyError):
    code = "entry_not_found"

    def __str__(self):  # KeyError would quote the message
        return str(self.args[0]) if self.args else "entry not found"


class BuildMismatchError(ShapedbError):
    """The output directory holds a database built by another command or builder version."""

    code = "build_mismatch"


class WriterError(ShapedbError):
    """The output database cannot be opened or written."""

    code = "database_write"
