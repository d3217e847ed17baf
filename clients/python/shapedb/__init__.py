"""shapedb SDK: the geometry protocol and the HTTP client.

The geometry protocol (``shapedb.geometry``) is specified in
``docs/descriptors.md``; it depends on numpy only. Its ``describe`` runs the
C client's describe compiled into the SDK when the install built it:
``shapedb.describe_backend`` is ``"c"`` or ``"numpy"``, and
``shapedb.set_describe_backend`` (or ``SHAPEDB_DESCRIBE=c|numpy``) forces one
(``shapedb.geometry.native``).

The sound of impacts (docs/physics.md, "Sound"): materials with damping
(``Material``, ``DampedMaterial``, ``MATERIALS``, ``material_by_name``,
``rescale_frequencies``), the modes' radiation (``RadiationMoments``,
``radiation_moments``, ``physics_moments``; the per-frequency function is
``shapedb.radiation.radiation``, the module's own name) and the synthesis
(``ModalSoundModel``, ``sound_model``, ``modal_impulses``, ``render``,
``synthesize``, ``write_wav``), imported on first use.
"""

from shapedb.errors import ShapedbError

__version__ = "0.1.0"
PROTOCOL_VERSION = 1

_SOUND = {
    "shapedb.materials": ("Material", "DampedMaterial", "MATERIALS", "material_by_name", "rescale_frequencies"),
    "shapedb.radiation": ("RadiationMoments", "radiation_moments", "physics_moments"),
    "shapedb.sound": ("ModalSoundModel", "sound_model", "modal_impulses", "render", "synthesize", "write_wav"),
}

_LAZY = {"Client": "shapedb.client", "AsyncClient": "shapedb.client", "MatchResult": "shapedb.results",
         "Physics": "shapedb.payload", **{name: module for module, names in _SOUND.items() for name in names}}

__all__ = ["ShapedbError", "PROTOCOL_VERSION", "__version__", "describe_backend", "set_describe_backend", *_LAZY]


def set_describe_backend(name: str | None) -> str | None:
    """Force the backend of ``shapedb.geometry.describe`` ("c" or "numpy"; None: the default).

    Returns the previously forced one (or None). See ``shapedb.geometry.native``.
    """
    from shapedb.geometry import native

    return native.set_backend(name)


def __getattr__(name: str) -> object:
    """Import the HTTP client lazily: the geometry protocol needs numpy only.

    ``describe_backend`` is computed on each access: the backend ``describe`` uses now.
    """
    if name == "describe_backend":
        from shapedb.geometry import native

        return native.active_backend()
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'shapedb' has no attribute {name!r}")
