"""shapedb.sound's default hit and listener, vertex normals, and WAV output to a file object."""

import io
import wave

import numpy as np
import pytest
import trimesh

from shapedb.errors import SoundInputError
from shapedb.radiation import RadiationMoments
from shapedb.sound import DEFAULT_DIRECTION, default_impact, default_listener, vertex_normals, write_wav


@pytest.mark.parametrize("flip", [False, True])
def test_vertex_normals_of_a_sphere_point_out(flip):
    m = trimesh.creation.icosphere(3, radius=2.0)
    faces = m.faces[:, ::-1] if flip else m.faces  # inward winding is turned outward
    n = vertex_normals(m.vertices, faces)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-12)
    assert np.min(np.einsum("ij,ij->i", n, m.vertices / 2.0)) > 0.999  # within 2.6 degrees of the radius


def test_default_impact_is_the_farthest_vertex_along_the_direction():
    m = trimesh.creation.icosphere(3, radius=1.0)
    center = np.array([0.1, -0.2, 0.05])
    v = m.vertices + center
    point, inward = default_impact(v, m.faces, center)
    d = DEFAULT_DIRECTION / np.linalg.norm(DEFAULT_DIRECTION)
    assert (point - center) @ d == pytest.approx(np.max((v - center) @ d))
    assert inward @ -(point - center) > 0.999
    with pytest.raises(SoundInputError):
        default_impact(v, m.faces, center, direction=[0.0, 0.0, 0.0])


def test_default_listener_is_outside_the_bounding_sphere():
    mom = RadiationMoments(np.zeros(1), np.zeros((1, 3)), np.ones(1), np.array([1.0, 2.0, 3.0]), 0.5)
    x = default_listener(mom)
    assert np.linalg.norm(x - mom.center) == pytest.approx(2.5)


def test_write_wav_to_a_file_object():
    buf = io.BytesIO()
    write_wav(buf, np.sin(np.arange(441) * 0.3), 44100)
    buf.seek(0)
    with wave.open(buf, "rb") as w:
        assert (w.getnframes(), w.getframerate(), w.getsampwidth()) == (441, 44100, 2)
