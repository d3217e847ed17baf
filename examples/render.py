"""Headless rendering of triangle meshes with PyBullet's TinyRenderer, PNG and GIF output.

A :class:`Renderer` owns its own ``DIRECT`` PyBullet connection holding only
visual shapes, so rendering never touches a physics world. Meshes are drawn
flat-shaded (vertices are split per face and carry the face normal); a mesh
whose vertices change every frame (a deformed body) is re-created by
:meth:`Renderer.set_vertices`.
"""

from __future__ import annotations

import os

import numpy as np
import pybullet as pb
from PIL import Image, ImageDraw

PALETTE = [(0.85, 0.37, 0.25), (0.25, 0.55, 0.85), (0.35, 0.7, 0.35), (0.9, 0.7, 0.2), (0.6, 0.4, 0.75),
           (0.3, 0.75, 0.75), (0.85, 0.45, 0.65), (0.55, 0.55, 0.55), (0.7, 0.5, 0.3), (0.45, 0.6, 0.2)]


def color(i):
    """An RGBA tuple for index i (cycling through :data:`PALETTE`)."""
    return (*PALETTE[i % len(PALETTE)], 1.0)


def _flat(vertices, faces):
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]  # (m, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return tri.reshape(-1, 3), np.repeat(n, 3, axis=0), np.arange(3 * len(f))


class Renderer:
    """Visual-only scene rendered by TinyRenderer.

    Parameters
    ----------
    width, height : int, image size in pixels
    """

    def __init__(self, width=480, height=360):
        self.width, self.height = int(width), int(height)
        self.client = pb.connect(pb.DIRECT)
        self._meshes = {}  # handle -> [body, faces, rgba]
        self._next = 0
        self.view = self.proj = None

    def close(self):
        if self.client is not None:
            pb.disconnect(self.client)
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _body(self, vertices, faces, rgba, pos=(0, 0, 0), orn=(0, 0, 0, 1)):
        v, n, idx = _flat(vertices, faces)
        vis = pb.createVisualShape(pb.GEOM_MESH, vertices=v.tolist(), normals=n.tolist(), indices=idx.tolist(),
                                   rgbaColor=list(rgba), specularColor=[0.1, 0.1, 0.1],
                                   physicsClientId=self.client)
        return pb.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=list(pos),
                                  baseOrientation=list(orn), physicsClientId=self.client)

    def add_mesh(self, vertices, faces, rgba=(0.8, 0.8, 0.8, 1.0), position=(0, 0, 0), rotation=None):
        """Add a mesh (vertices in its local frame, placed at position/rotation); returns a handle."""
        orn = (0, 0, 0, 1) if rotation is None else _quat(rotation)
        h = self._next
        self._next += 1
        self._meshes[h] = [self._body(vertices, faces, rgba, position, orn), np.asarray(faces), rgba]
        return h

    def add_ground(self, half_size=1.5, z=0.0, rgba=(0.82, 0.82, 0.8, 1.0)):
        """A thin grey slab whose top face is the plane z."""
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[half_size, half_size, 0.005], rgbaColor=list(rgba),
                                   physicsClientId=self.client)
        return pb.createMultiBody(0, -1, vis, basePosition=[0, 0, z - 0.005], physicsClientId=self.client)

    def set_pose(self, handle, position, rotation):
        """Place a mesh: its local frame at ``position`` (3,) with rotation matrix (3, 3)."""
        pb.resetBasePositionAndOrientation(self._meshes[handle][0], list(position), list(_quat(rotation)),
                                           physicsClientId=self.client)

    def set_vertices(self, handle, vertices):
        """Replace a mesh's vertices (same faces), expressed in world coordinates."""
        body, faces, rgba = self._meshes[handle]
        pb.removeBody(body, physicsClientId=self.client)
        self._meshes[handle][0] = self._body(vertices, faces, rgba)

    def look_at(self, eye, target, up=(0, 0, 1), fov=40.0, near=0.05, far=50.0):
        """Set the camera."""
        self.view = pb.computeViewMatrix(list(eye), list(target), list(up), physicsClientId=self.client)
        self.proj = pb.computeProjectionMatrixFOV(fov, self.width / self.height, near, far,
                                                  physicsClientId=self.client)

    def image(self, shadow=True, light=(0.2, -0.3, 3.0)):
        """The current view as an (h, w, 3) uint8 array."""
        if self.view is None:
            raise RuntimeError("call look_at first")
        _, _, rgba, _, _ = pb.getCameraImage(self.width, self.height, self.view, self.proj,
                                             renderer=pb.ER_TINY_RENDERER, shadow=int(shadow),
                                             lightDirection=list(light), lightAmbientCoeff=0.55,
                                             lightDiffuseCoeff=0.5, physicsClientId=self.client)
        return np.reshape(np.asarray(rgba, dtype=np.uint8), (self.height, self.width, 4))[:, :, :3].copy()


def _quat(R):
    from examples.bullet_bodies import quat_from_matrix

    return quat_from_matrix(R)


def caption(image, text):
    """A copy of an (h, w, 3) uint8 image with ``text`` written at the top left."""
    img = Image.fromarray(image)
    d = ImageDraw.Draw(img)
    d.text((6, 4), text, fill=(20, 20, 20))
    return np.asarray(img)


def save_png(image, path):
    """Write an (h, w, 3) uint8 image as PNG."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    Image.fromarray(image).save(path, optimize=True)


def save_gif(images, path, fps=20, colors=128):
    """Write (h, w, 3) uint8 frames as a looping animated GIF (adaptive palette of ``colors``)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    frames = [Image.fromarray(im).convert("P", palette=Image.ADAPTIVE, colors=colors) for im in images]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(round(1000 / fps)), loop=0,
                   optimize=True)


def side_by_side(left, right, gap=8):
    """Two (h, w, 3) images next to each other on white (same height)."""
    h = max(left.shape[0], right.shape[0])
    out = np.full((h, left.shape[1] + gap + right.shape[1], 3), 255, dtype=np.uint8)
    out[:left.shape[0], :left.shape[1]] = left
    out[:right.shape[0], left.shape[1] + gap:] = right
    return out
