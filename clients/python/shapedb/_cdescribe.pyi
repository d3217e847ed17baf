# Types of the compiled describe (shapedb/_cdescribe.c).
from typing import Any

PROTOCOL: int
MAX_FRAMES: int

class Error(Exception):
    """args: (status: int, name: str, message: str)."""

Frame = tuple[bytearray, bytearray | None, bytearray | None]

def describe(vertices: Any, faces: Any, kind: str, grid: int, occupancy: str, /) -> tuple[
    float, bytearray, float, bytearray, tuple[Frame, ...], bytearray | None, int | None, int, int, int, str]: ...
