"""The sound API at the package's top level, and its errors in shapedb.errors."""

import pytest

import shapedb
from shapedb import errors, materials, radiation, sound


@pytest.mark.parametrize("module,names", [
    (materials, ("Material", "DampedMaterial", "MATERIALS", "material_by_name", "rescale_frequencies")),
    (radiation, ("RadiationMoments", "radiation_moments", "physics_moments")),
    (sound, ("ModalSoundModel", "sound_model", "modal_impulses", "render", "synthesize", "write_wav")),
])
def test_top_level_names_are_the_modules_objects(module, names):
    for name in names:
        assert getattr(shapedb, name) is getattr(module, name)
        assert name in shapedb.__all__


@pytest.mark.parametrize("name,code", [("InvalidMaterialError", "invalid_material"),
                                       ("UnknownMaterialError", "unknown_material"),
                                       ("SoundInputError", "invalid_sound_input")])
def test_sound_errors_live_in_shapedb_errors(name, code):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.ShapedbError) and issubclass(cls, ValueError) and cls.code == code
    where = materials if "Material" in name else radiation
    assert getattr(where, name) is cls  # still importable from where they were defined before


def test_unknown_material_through_the_top_level():
    with pytest.raises(errors.UnknownMaterialError, match="known: aluminium"):
        shapedb.material_by_name("unobtainium")
