"""HTTP clients of the shapedb service: :class:`Client` (sync) and :class:`AsyncClient`.

Both reuse connections (one ``httpx`` client each), time out, and retry only
on connection errors and 503, with exponential back-off. msgpack travels by
default. A mesh is matched by its locally computed descriptor by default: the
SDK describes it and only the descriptor and T are sent.
"""

import asyncio
import time
from collections import OrderedDict

import httpx

from shapedb import api
from shapedb.errors import ServiceUnavailableError, TransportError
from shapedb.geometry.tolerances import DEFAULT_GRID

DEFAULT_TIMEOUT = 10.0
DEFAULT_RETRIES = 3
BACKOFF = 0.05
PHYSICS_CACHE = 256


class _Common:
    def __init__(self, url, timeout, retries, wire_format, grid):
        if wire_format not in ("msgpack", "json"):
            raise ValueError(f"wire_format must be 'msgpack' or 'json', got {wire_format!r}")
        if retries < 0:
            raise ValueError("retries must be >= 0")
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.retries = retries
        self.wire_format = wire_format
        self.grid = grid
        self._etags = OrderedDict()  # entry id -> (etag, blob, db version)

    @property
    def _binary(self):
        return self.wire_format == "msgpack"

    def _headers(self, content_type=None):
        h = {"Accept": api.MSGPACK if self._binary else api.JSON}
        if content_type:
            h["Content-Type"] = content_type
        return h

    def _match_body(self, vertices, faces, descriptor, local, kind, occupancy, mode, include_physics, extra):
        opts = dict(kind=kind if descriptor is None else descriptor.kind,
                    occupancy=occupancy if descriptor is None else descriptor.occupancy,
                    mode=mode, include_physics=include_physics, **extra)
        if descriptor is None and local:
            descriptor = api.local_descriptor(vertices, faces, opts["kind"], opts["occupancy"], self.grid)
        if descriptor is not None:
            return api.descriptor_query(descriptor, self._binary, **opts)
        return api.mesh_query(vertices, faces, self._binary, **opts)

    def _batch_body(self, meshes, descriptors, local, kind, occupancy, mode, include_physics, extra):
        if descriptors is not None:
            queries = [self._match_body(None, None, d, local, kind, occupancy, mode, include_physics, extra)
                       for d in descriptors]
        else:
            queries = [self._match_body(v, f, None, local, kind, occupancy, mode, include_physics, extra)
                       for v, f in meshes]
        return {"queries": queries}

    def _physics_request(self, entry_id):
        """(path, headers, cached) of a conditional physics fetch."""
        cached = self._etags.get(entry_id)
        headers = self._headers()
        if cached:
            headers["If-None-Match"] = cached[0]
        return f"/v1/entries/{int(entry_id)}/physics", headers, cached

    def _physics_response(self, entry_id, resp, cached):
        if resp.status_code == 304 and cached:
            self._etags.move_to_end(entry_id)
            return cached[1]
        if resp.status_code >= 400:
            self._parse(resp)
        if resp.headers.get("etag"):
            self._cache_put(entry_id, resp.headers["etag"], resp.content)
        return resp.content

    def _parse(self, resp):
        body = api.decode_body(resp.content, resp.headers.get("content-type", ""))
        if resp.status_code >= 400:
            api.raise_for_error(resp.status_code, body)
        return body

    def _cache_put(self, entry_id, etag, blob):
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

    def __init__(self, url, timeout=DEFAULT_TIMEOUT, retries=DEFAULT_RETRIES, wire_format="msgpack",
                 grid=DEFAULT_GRID, transport=None):
        super().__init__(url, timeout, retries, wire_format, grid)
        self._http = httpx.Client(base_url=self.url, timeout=timeout, transport=transport)

    def close(self):
        self._http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _request(self, method, path, **kw):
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

    def _post(self, path, body):
        content, ctype = api.encode_body(body, self.wire_format)
        return self._parse(self._request("POST", path, content=content, headers=self._headers(ctype)))

    def match(self, vertices=None, faces=None, *, descriptor=None, local=True, kind="improved_voxel",
              occupancy="surface", mode="exact", include_physics=True, **extra):
        """Match a mesh (vertices (n,3), faces (m,3)) or a precomputed Descriptor.

        With ``local=True`` (default) the mesh's descriptor is computed here and only
        it is sent. Extra keyword options (``k``, ``radius``, ``frame``, ``density``)
        are passed to the server as they are.

        Returns
        -------
        MatchResult
        """
        body = self._match_body(vertices, faces, descriptor, local, kind, occupancy, mode, include_physics, extra)
        return api.parse_match(self._post("/v1/match", body))

    def match_batch(self, meshes=None, *, descriptors=None, local=True, kind="improved_voxel",
                    occupancy="surface", mode="exact", include_physics=True, **extra):
        """Match many meshes [(vertices, faces), ...] or Descriptors in one request.

        Returns a list in query order: a MatchResult per answered query, and, in the
        slot of a query the server refused, its typed ServerError (returned, not raised,
        so one bad fragment does not lose the others).
        """
        body = self._post("/v1/match/batch", self._batch_body(meshes, descriptors, local, kind, occupancy, mode,
                                                              include_physics, extra))
        return [api.parse_batch_item(r) for r in body["results"]]

    def physics(self, entry_id):
        """The raw physics blob (bytes) of an entry, cached by its ETag."""
        path, headers, cached = self._physics_request(entry_id)
        return self._physics_response(entry_id, self._request("GET", path, headers=headers), cached)

    def entry(self, entry_id):
        """Metadata (dict) of an entry."""
        return self._parse(self._request("GET", f"/v1/entries/{int(entry_id)}", headers=self._headers()))

    def info(self):
        """The service's database manifest and sizes (dict)."""
        return self._parse(self._request("GET", "/v1/info", headers=self._headers()))

    def health(self):
        """True when the service is ready (a database is loaded)."""
        try:
            return self._request("GET", "/readyz").status_code == 200
        except TransportError:
            return False


class AsyncClient(_Common):
    """Asynchronous client; same methods as :class:`Client`, as coroutines."""

    def __init__(self, url, timeout=DEFAULT_TIMEOUT, retries=DEFAULT_RETRIES, wire_format="msgpack",
                 grid=DEFAULT_GRID, transport=None):
        super().__init__(url, timeout, retries, wire_format, grid)
        self._http = httpx.AsyncClient(base_url=self.url, timeout=timeout, transport=transport)

    async def aclose(self):
        await self._http.aclose()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        await self.aclose()

    async def _request(self, method, path, **kw):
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

    async def _post(self, path, body):
        content, ctype = api.encode_body(body, self.wire_format)
        return self._parse(await self._request("POST", path, content=content, headers=self._headers(ctype)))

    async def match(self, vertices=None, faces=None, *, descriptor=None, local=True, kind="improved_voxel",
                    occupancy="surface", mode="exact", include_physics=True, **extra):
        body = self._match_body(vertices, faces, descriptor, local, kind, occupancy, mode, include_physics, extra)
        return api.parse_match(await self._post("/v1/match", body))

    async def match_batch(self, meshes=None, *, descriptors=None, local=True, kind="improved_voxel",
                          occupancy="surface", mode="exact", include_physics=True, **extra):
        body = await self._post("/v1/match/batch", self._batch_body(meshes, descriptors, local, kind, occupancy,
                                                                    mode, include_physics, extra))
        return [api.parse_batch_item(r) for r in body["results"]]

    async def physics(self, entry_id):
        path, headers, cached = self._physics_request(entry_id)
        return self._physics_response(entry_id, await self._request("GET", path, headers=headers), cached)

    async def entry(self, entry_id):
        return self._parse(await self._request("GET", f"/v1/entries/{int(entry_id)}", headers=self._headers()))

    async def info(self):
        return self._parse(await self._request("GET", "/v1/info", headers=self._headers()))

    async def health(self):
        try:
            return (await self._request("GET", "/readyz")).status_code == 200
        except TransportError:
            return False
