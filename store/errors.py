"""Typed errors of the storage layer (reading and writing a database)."""

from shapedb.errors import ShapedbError


class DatabaseError(ShapedbError):
    code = "database_error"


class CorruptDatabaseError(DatabaseError):
    code = "database_corrupt"


class PayloadCorruptError(CorruptDatabaseError):
    """A payload blob that does not match the checksum its meta record stores (docs/database.md,
    "Integrity at read"); ``entry_id`` names the entry. Other entries are not affected."""

    code = "data_corrupt"

    def __init__(self, entry_id, message):
        super().__init__(message)
        self.entry_id = int(entry_id)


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
