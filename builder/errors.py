"""Typed errors raised by the offline builder.

Every failure of a pipeline stage is a subclass of :class:`BuilderError`, so a
caller building many shapes can skip one failing shape with a single
``except BuilderError`` and still let programming errors (``TypeError``,
``ValueError`` from input validation, ...) propagate.
"""

from __future__ import annotations

from shapedb.errors import ShapedbError


class BuilderError(ShapedbError, RuntimeError):
    """Base class of all builder stage failures."""

    code = "builder_error"


class TetrahedralizationError(BuilderError):
    """The volumetric mesh could not be produced (fTetWild failed or is missing)."""

    code = "tetrahedralization_failed"


class ModalAnalysisError(BuilderError):
    """The eigen-solve failed or its result is not physically consistent."""

    code = "modal_analysis_failed"


class CollisionError(BuilderError):
    """No collision shape could be built for the surface mesh."""

    code = "collision_failed"
