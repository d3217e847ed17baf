"""Typed errors of the SDK.

Every error has a stable machine-readable ``code``; the service maps codes to
HTTP status in one place and the C client uses the same names.
"""


class ShapedbError(Exception):
    """Base of every shapedb error."""

    code: str = "shapedb_error"


class MeshError(ShapedbError, ValueError):
    """The input mesh cannot be used."""

    code = "invalid_mesh"


class MeshShapeError(MeshError):
    code = "mesh_shape"


class EmptyMeshError(MeshError):
    code = "empty_mesh"


class NonFiniteError(MeshError):
    code = "non_finite"


class FaceIndexError(MeshError):
    code = "face_index"


class DegenerateMeshError(MeshError):
    code = "degenerate_mesh"


class NotWatertightError(MeshError):
    code = "not_watertight"


class DescriptorError(ShapedbError, ValueError):
    """A descriptor (or its wire form) is malformed."""

    code = "invalid_descriptor"


class WireError(ShapedbError, ValueError):
    """An encoded array or message is malformed."""

    code = "invalid_encoding"


class ServerError(ShapedbError):
    """An error answered by the service: carries its status, code and message."""

    code = "server_error"

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(f"[{status} {code}] {message}")
        self.status = status
        self.code = code
        self.message = message


class NotFoundError(ServerError):
    """404: unknown entry or route."""


class RequestRejectedError(ServerError):
    """4xx other than 404: the request was malformed or over a limit."""


class ServiceUnavailableError(ServerError):
    """503: no database loaded yet, or the service is shutting down."""


class BlobMismatchError(ShapedbError):
    """A physics blob whose sha256 is not the one its ETag names (corrupted in transit or at
    rest): the client caches nothing."""

    code = "blob_mismatch"


class TransportError(ShapedbError):
    """The service could not be reached (after retries)."""

    code = "transport_error"


class InvalidMaterialError(ShapedbError, ValueError):
    """A material parameter is out of range (not finite, E or rho <= 0, nu outside (-1, 0.5),
    negative damping) (:mod:`shapedb.materials`)."""

    code = "invalid_material"


class UnknownMaterialError(ShapedbError, ValueError):
    """No material of that name in :data:`shapedb.materials.MATERIALS`; the message lists the known names."""

    code = "unknown_material"


class SoundInputError(ShapedbError, ValueError):
    """An input of the radiation or synthesis functions (:mod:`shapedb.radiation`, :mod:`shapedb.sound`)
    has a wrong shape, dtype or value."""

    code = "invalid_sound_input"
