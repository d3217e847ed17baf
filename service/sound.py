"""``GET /v1/entries/{id}/sound``: the sound of one hit on an entry, at a real size, as a WAV.

The entry is stored at unit volume (the normalized frame); :func:`entry_sound` scales it to
``size`` (the cube root of its volume, in m: the query frame of ``T = diag(1/size)``, no
stretch), sets the material's density, and synthesizes one hit with
:func:`shapedb.sound.one_hit` (its default point, impulse and listener; docs/physics.md,
"Sound").
"""

from __future__ import annotations

import io

import numpy as np

from service.errors import InvalidRequest
from service.matching import stored_physics
from service.settings import Settings
from service.state import LoadedDatabase
from shapedb.materials import material_by_name
from shapedb.sound import one_hit, write_wav


def entry_sound(db: LoadedDatabase, entry_id: int, settings: Settings, material: str, size: float,
                duration: float, rate: int, n_modes: int | None) -> bytes:
    """The WAV bytes (mono, 16-bit PCM) of one hit on entry ``entry_id``.

    Raises
    ------
    InvalidRequest (422) when ``duration * rate`` exceeds ``settings.max_sound_samples``;
    UnknownMaterialError (422) for a material not in :data:`shapedb.materials.MATERIALS`;
    what the payload read raises (404 unknown entry, 500 ``data_corrupt``).
    """
    samples = round(duration * rate)
    if samples > settings.max_sound_samples:
        raise InvalidRequest(f"{duration:g} s at {rate} Hz is {samples} samples, over the limit of "
                             f"{settings.max_sound_samples}")
    mat = material_by_name(material)
    T = np.diag([1.0 / size, 1.0 / size, 1.0 / size, 1.0])
    ph = stored_physics(db.payload_bytes(entry_id), entry_id).in_query_frame(T, density=mat.density,
                                                                           adapt="similarity")
    hit = one_hit(ph, mat, duration, rate, n_modes=n_modes)
    out = io.BytesIO()
    write_wav(out, hit.samples, rate)
    return out.getvalue()
