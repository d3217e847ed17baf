"""HTTP clients of the shapedb service: :class:`Client` (sync) and :class:`AsyncClient`.

Both reuse connections (one ``httpx`` client each), time out, and retry only
on connection errors and 503, with exponential back-off. msgpack travels by
default. A mesh is matched by its locally computed descriptor by default: the
SDK describes it and only the descriptor and T are sent.
"""

from __future__ import annotations

import asyncio
import hashlib
import time
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import httpx
from numpy.typing import ArrayLike

from shapedb import messages
from shapedb.errors import BlobMismatchError, MeshShapeError, ServerError, ServiceUnavailableError, TransportError
from shapedb.geometry.descriptor import Descriptor
from shapedb.geometry.tolerances import DEFAULT_GRID
from shapedb.results import MatchResult

DEFAULT_TIMEOUT = 10.0
DEFAULT_RETRIES = 3
BACKOFF = 0.05
PHYSICS_CACHE = 256


def etag_sha256(etag: str) -> str | None:
    """The payload sha256 (64 lowercase hex) an ETag ``"<db prefix>-<sha256>"`` names
    (docs/api.md), or None when the tag has another form (then the blob is not cached)."""
    tag = etag.strip().removeprefix("W/").strip('"')
    sha = tag.rpartition("-")[2]
    if len(sha) == 64 and all(c in "0123456789abcdef" for c in sha):
        return sha
    return None


class _Common:
    def __init__(self, url: str, timeout: float, retries: int, wire_format: str, grid: int) -> None:
        if wire_format not in ("msgpack", "json"):
            raise ValueError(f"wire_format must be 'msgpack' or 'json', got {wire_format!r}")
        if retries < 0:
            raise ValueError("retries must be >= 0")
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.retries = retries
        self.wire_format = wire_format
        self.grid = grid
        self._etags: OrderedDict[int, tuple[str, bytes]] = OrderedDict()  # entry id -> (etag, blob)

    @property
    def _binary(self) -> bool:
        return self.wire_format == "msgpack"

    def _headers(self, content_type: str | None = None) -> dict[str, str]:
        h = {"Accept": messages.MSGPACK if self._binary else messages.JSON}
        if content_type:
            h["Content-Type"] = content_type
        return h

    def _match_body(self, vertices: ArrayLike | None, faces: ArrayLike | None, descriptor: Descriptor | None,
                    local: bool, kind: str, occupancy: str, mode: str, include_physics: bool,
                    extra: dict[str, Any]) -> tuple[dict[str, Any], int | None]:
        """(request body, the query's genus when this client knows it: from the descriptor sent)."""
        opts = dict(kind=kind if descriptor is None else descriptor.kind,
                    occupancy=occupancy if descriptor is None else descriptor.occupancy,
                    mode=mode, include_physics=include_physics, **extra)
        if descriptor is None and local and vertices is not None and faces is not None:
            descriptor = messages.local_descriptor(vertices, faces, opts["kind"], opts["occupancy"], self.grid)
        if descriptor is not None:
            return messages.descriptor_query(descriptor, self._binary, **opts), descriptor.genus
        if vertices is None or faces is None:
            raise MeshShapeError("a match needs vertices (n, 3) and faces (m, 3), or a descriptor")
        return messages.mesh_query(vertices, faces, self._binary, **opts), None

    def _batch_body(self, meshes: Sequence[tuple[ArrayLike, ArrayLike]] | None,
                    descriptors: Sequence[Descriptor] | None, local: bool, kind: str, occupancy: str, mode: str,
                    include_physics: bool, extra: dict[str, Any]) -> tuple[dict[str, Any], list[int | None]]:
        """(request body, each query's genus as :meth:`_match_body` knows it)."""
        if descriptors is not None:
            parts = [self._match_body(None, None, d, local, kind, occupancy, mode, include_physics, extra)
                     for d in descriptors]
        elif meshes is not None:
            parts = [self._match_body(v, f, None, local, kind, occupancy, mode, include_physics, extra)
                     for v, f in meshes]
        else:
            raise TypeError("match_batch needs meshes or descriptors")
        return {"queries": [body for body, _ in parts]}, [genus for _, genus in parts]

    def _physics_request(self, entry_id: int) -> tuple[str, dict[str, str], tuple[str, bytes] | None]:
        """(path, headers, cached) of a conditional physics fetch."""
        cached = self._etags.get(entry_id)
        headers = self._headers()
        if cached:
            headers["If-None-Match"] = cached[0]
        return f"/v1/entries/{int(entry_id)}/physics", headers, cached

    def _physics_response(self, entry_id: int, resp: httpx.Response, cached: tuple[str, bytes] | None) -> bytes:
        if resp.status_code == 304 and cached:
            self._etags.move_to_end(entry_id)
            return cached[1]
        if resp.status_code >= 400:
            self._parse(resp)
        etag = resp.headers.get("etag")
        sha = etag_sha256(etag) if etag else None
        if sha is not None:
            got = hashlib.sha256(resp.content).hexdigest()
            if got != sha:
                raise BlobMismatchError(f"physics blob of entry {entry_id}: sha256 {got} is not its ETag's {sha}")
            self._cache_put(entry_id, etag, resp.content)
        return resp.content

    def _parse(self, resp: httpx.Response) -> Any:
        body = messages.decode_body(resp.content, resp.headers.get("content-type", ""))
        if resp.status_code >= 400:
            messages.raise_for_error(resp.status_code, body)
        return body

    def _cache_put(self, entry_id: int, etag: str, blob: bytes) -> None:
        self._etags[entry_id] = (etag, blob)
        self._etags.move_to_end(entry_id)
        while len(self._etags) > PHYSICS_CACHE:
            self._etags.popitem(last=False)


class Client(_Common):
    """Synchronous client.

    Parameters
    ----------
    url : str, e.g. "http://127.0.0.1:8000"
    timeout : float, seconds per request
    retries : int, extra attempts on connection errors and 503
    wire_format : "msgpack" (default) or "json"
    grid : int, grid of locally computed descriptors (must equal the database's)
    """

    def __init__(self, url: str, timeout: float = DEFAULT_TIMEOUT, retries: int = DEFAULT_RETRIES,
                 wire_format: str = "msgpack", grid: int = DEFAULT_GRID, transport: httpx.BaseTransport | None = None,
                 ) -> None:
        super().__init__(url, timeout, retries, wire_format, grid)
        self._http = httpx.Client(base_url=self.url, timeout=timeout, transport=transport)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        for attempt in range(self.retries + 1):
            try:
                resp = self._http.request(method, path, **kw)
            except (httpx.ConnectError, httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError,
                    httpx.ConnectTimeout) as exc:
                if attempt == self.retries:
                    raise TransportError(f"{method} {self.url}{path}: {exc}") from None
            else:
                if resp.status_code != 503 or attempt == self.retries:
                    return resp
            time.sleep(BACKOFF * 2**attempt)
        raise ServiceUnavailableError(503, "unavailable", "retries exhausted")  # unreachable

    def _post(self, path: str, body: dict[str, Any]) -> Any:
        content, ctype = messages.encode_body(body, self.wire_format)
        return self._parse(self._request("POST", path, content=content, headers=self._headers(ctype)))

    def match(self, vertices: ArrayLike | None = None, faces: ArrayLike | None = None, *,
              descriptor: Descriptor | None = None, local: bool = True, kind: str = "improved_voxel",
              occupancy: str = "surface", mode: str = "exact", include_physics: bool = True,
              **extra: Any) -> MatchResult:
        """Match a mesh or a precomputed Descriptor.

        Parameters
        ----------
        vertices : (n, 3) float64 array_like, the mesh's vertices (or None with ``descriptor``)
        faces : (m, 3) int64 array_like, its triangles as vertex indices
        descriptor : Descriptor, optional, sent instead of a mesh
        local : bool, compute the mesh's descriptor here and send only it (default)
        kind, occupancy : the descriptor's kind and occupancy rule (``shapedb.geometry.KINDS``)
        mode : "exact" or "paper", the index's search mode
        include_physics : bool, inline the entry's physics payload in the answer
        **extra : further options (``k``, ``radius``, ``frame``, ``density``), passed to the server as they are

        Returns
        -------
        MatchResult
        """
        body, genus = self._match_body(vertices, faces, descriptor, local, kind, occupancy, mode, include_physics,
                                       extra)
        return messages.parse_match(self._post("/v1/match", body), genus)

    def match_batch(self, meshes: Sequence[tuple[ArrayLike, ArrayLike]] | None = None, *,
                    descriptors: Sequence[Descriptor] | None = None, local: bool = True,
                    kind: str = "improved_voxel", occupancy: str = "surface", mode: str = "exact",
                    include_physics: bool = True, **extra: Any) -> list[MatchResult | ServerError]:
        """Match many meshes [(vertices (n, 3) float64, faces (m, 3) int64), ...] or Descriptors in one request.

        Returns a list in query order: a MatchResult per answered query, and, in the
        slot of a query the server refused, its typed ServerError (returned, not raised,
        so one bad fragment does not lose the others).
        """
        request, genera = self._batch_body(meshes, descriptors, local, kind, occupancy, mode, include_physics, extra)
        body = self._post("/v1/match/batch", request)
        return [messages.parse_batch_item(r, g) for r, g in zip(body["results"], genera)]

    def physics(self, entry_id: int) -> bytes:
        """The raw physics blob (bytes) of an entry, cached by its ETag."""
        path, headers, cached = self._physics_request(entry_id)
        return self._physics_response(entry_id, self._request("GET", path, headers=headers), cached)

    def entry(self, entry_id: int) -> dict[str, Any]:
        """Metadata (dict) of an entry."""
        return self._parse(self._request("GET", f"/v1/entries/{int(entry_id)}", headers=self._headers()))

    def info(self) -> dict[str, Any]:
        """The service's database manifest and sizes (dict)."""
        return self._parse(self._request("GET", "/v1/info", headers=self._headers()))

    def health(self) -> bool:
        """True when the service is ready (a database is loaded)."""
        try:
            return self._request("GET", "/readyz").status_code == 200
        except TransportError:
            return False


class AsyncClient(_Common):
    """Asynchronous client; same methods as :class:`Client`, as coroutines."""

    def __init__(self, url: str, timeout: float = DEFAULT_TIMEOUT, retries: int = DEFAULT_RETRIES,
                 wire_format: str = "msgpack", grid: int = DEFAULT_GRID,
                 transport: httpx.AsyncBaseTransport | None = None) -> None:
        super().__init__(url, timeout, retries, wire_format, grid)
        self._http = httpx.AsyncClient(base_url=self.url, timeout=timeout, transport=transport)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        for attempt in range(self.retries + 1):
            try:
                resp = await self._http.request(method, path, **kw)
            except (httpx.ConnectError, httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError,
                    httpx.ConnectTimeout) as exc:
                if attempt == self.retries:
                    raise TransportError(f"{method} {self.url}{path}: {exc}") from None
            else:
                if resp.status_code != 503 or attempt == self.retries:
                    return resp
            await asyncio.sleep(BACKOFF * 2**attempt)
        raise ServiceUnavailableError(503, "unavailable", "retries exhausted")  # unreachable

    async def _post(self, path: str, body: dict[str, Any]) -> Any:
        content, ctype = messages.encode_body(body, self.wire_format)
        return self._parse(await self._request("POST", path, content=content, headers=self._headers(ctype)))

    async def match(self, vertices: ArrayLike | None = None, faces: ArrayLike | None = None, *,
                    descriptor: Descriptor | None = None, local: bool = True, kind: str = "improved_voxel",
                    occupancy: str = "surface", mode: str = "exact", include_physics: bool = True,
                    **extra: Any) -> MatchResult:
        body, genus = self._match_body(vertices, faces, descriptor, local, kind, occupancy, mode, include_physics,
                                       extra)
        return messages.parse_match(await self._post("/v1/match", body), genus)

    async def match_batch(self, meshes: Sequence[tuple[ArrayLike, ArrayLike]] | None = None, *,
                          descriptors: Sequence[Descriptor] | None = None, local: bool = True,
                          kind: str = "improved_voxel", occupancy: str = "surface", mode: str = "exact",
                          include_physics: bool = True, **extra: Any) -> list[MatchResult | ServerError]:
        request, genera = self._batch_body(meshes, descriptors, local, kind, occupancy, mode, include_physics, extra)
        body = await self._post("/v1/match/batch", request)
        return [messages.parse_batch_item(r, g) for r, g in zip(body["results"], genera)]

    async def physics(self, entry_id: int) -> bytes:
        path, headers, cached = self._physics_request(entry_id)
        return self._physics_response(entry_id, await self._request("GET", path, headers=headers), cached)

    async def entry(self, entry_id: int) -> dict[str, Any]:
        return self._parse(await self._request("GET", f"/v1/entries/{int(entry_id)}", headers=self._headers()))

    async def info(self) -> dict[str, Any]:
        return self._parse(await self._request("GET", "/v1/info", headers=self._headers()))

    async def health(self) -> bool:
        try:
            return (await self._request("GET", "/readyz")).status_code == 200
        except TransportError:
            return False
