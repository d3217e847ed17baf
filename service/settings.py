"""Service settings (pydantic-settings), read from ``SHAPEDB_*`` environment variables.

Unsafe values are refused at construction with a message naming the setting,
so a misconfigured server fails at start-up, not on the first request.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: Shortest admin token accepted.
MIN_TOKEN_CHARS = 16
#: Name of the pointer file (in ``db_root``) that every worker polls.
POINTER_NAME = ".shapedb-current"
#: Name of the progress record (in ``db_root``) of the background build of ``shapedb serve --build``.
BUILD_RECORD_NAME = ".shapedb-build.json"


class Settings(BaseSettings):
    """Everything the service reads from its environment.

    Attributes
    ----------
    db : directory of the database served at start-up (``SHAPEDB_DB``).
    db_root : admin loads must resolve (realpath) under this directory; it
        also holds the pointer file ``.shapedb-current`` that makes every
        worker switch. Required when ``admin_token`` is set.
    admin_token : bearer token of the admin routes; ``None`` turns them off (404).
    max_body_bytes : largest request body, enforced while reading (413).
    max_vertices, max_faces : largest query mesh (413).
    max_batch : most queries in one ``/v1/match/batch`` (413).
    max_k : largest ``k`` (422 above).
    max_sound_samples : most samples (duration x rate) of one ``GET /v1/entries/{id}/sound`` (422 above).
    default_kind, default_occupancy, search_radius : match defaults.
    workers, threads : worker processes and threadpool size per worker; they
        size LMDB's reader table (``max_readers``), shared by all processes.
    poll_interval : seconds between two checks of the pointer file.
    bench_routes : include the router of ``GET`` and ``POST /v1/_empty`` (bench/bench_http.py's
        baselines, service/routers/bench.py); off: they do not exist (404).
    fast_path : answer msgpack descriptor queries with the compiled path
        (service/fastpath; same responses); false: always the Python path.
    ui : serve the read-only web console (service/ui, docs/console.md) at ``/ui``; off: it does
        not exist (404).
    """

    model_config = SettingsConfigDict(env_prefix="SHAPEDB_", extra="forbid", frozen=True)

    db: Path | None = None
    db_root: Path | None = None
    admin_token: SecretStr | None = None
    max_body_bytes: int = Field(32 * 1024 * 1024, ge=1024, le=1024 * 1024 * 1024)
    max_vertices: int = Field(200_000, ge=4, le=10_000_000)
    max_faces: int = Field(400_000, ge=4, le=20_000_000)
    max_batch: int = Field(64, ge=1, le=10_000)
    max_k: int = Field(100, ge=1, le=10_000)
    max_sound_samples: int = Field(480_000, ge=1_000, le=10_000_000)
    default_kind: Literal["moment", "voxel", "improved_voxel"] = "improved_voxel"
    default_occupancy: Literal["surface", "nodes"] = "surface"
    search_radius: int = Field(6, ge=0, le=32768)
    workers: int = Field(1, ge=1, le=64)
    threads: int = Field(40, ge=1, le=256)
    poll_interval: float = Field(0.5, gt=0.0, le=60.0)
    bench_routes: bool = False
    fast_path: bool = True
    ui: bool = True

    @field_validator("admin_token", mode="before")
    @classmethod
    def _token(cls, v):
        if v is None or (isinstance(v, str) and v == ""):
            return None
        raw = v.get_secret_value() if isinstance(v, SecretStr) else v
        if not isinstance(raw, str) or len(raw) < MIN_TOKEN_CHARS:
            raise ValueError(f"admin_token must have at least {MIN_TOKEN_CHARS} characters (or be unset)")
        if raw != raw.strip() or any(not c.isprintable() for c in raw):
            raise ValueError("admin_token must be printable with no surrounding whitespace")
        return raw

    @field_validator("db", "db_root", mode="after")
    @classmethod
    def _dir(cls, v: Path | None):
        if v is None:
            return None
        p = Path(os.path.realpath(v))
        if not p.is_dir():
            raise ValueError(f"{v} is not a directory")
        return p

    @model_validator(mode="after")
    def _consistent(self):
        if self.admin_token is not None and self.db_root is None:
            raise ValueError("admin_token is set but db_root is not: admin loads need a root to stay under")
        if self.db_root is not None and self.db_root == Path("/"):
            raise ValueError("db_root must not be the file-system root")
        return self

    # ------------------------------------------------------------- derived

    @property
    def admin_enabled(self) -> bool:
        return self.admin_token is not None

    @property
    def max_readers(self) -> int:
        """LMDB reader slots: every thread of every worker, the event loop, and slack."""
        return self.workers * (self.threads + 2) + 8

    @property
    def pointer_path(self) -> Path | None:
        return None if self.db_root is None else self.db_root / POINTER_NAME

    @property
    def build_record_path(self) -> Path | None:
        """The background build's progress record (store/progress.py), reported by /readyz and /v1/info."""
        return None if self.db_root is None else self.db_root / BUILD_RECORD_NAME

    def display_path(self, path) -> str:
        """``path`` relative to ``db_root`` when it lies under it, else as given (str)."""
        path = str(path)
        root = self.db_root
        if root is not None and path.startswith(str(root) + os.sep):
            return os.path.relpath(path, root)
        return path

    def under_root(self, path) -> Path:
        """The realpath of ``path`` (relative paths are taken from ``db_root``) if under ``db_root``.

        Raises
        ------
        ValueError if admin loads are off, or the path escapes the root.
        """
        if self.db_root is None:
            raise ValueError("no db_root configured")
        p = Path(path)
        full = Path(os.path.realpath(p if p.is_absolute() else self.db_root / p))
        root = self.db_root
        if full == root or root not in full.parents:
            raise ValueError(f"{path} is not a directory under the database root")
        return full
