// The public HTTP routes the console reads (docs/api.md); nothing else. Answers are JSON or
// msgpack as asked; an error answer becomes an ApiError carrying its typed {code, message}.
import { decode } from "@msgpack/msgpack";

export const MSGPACK = "application/msgpack";

/** Content-Type of a mesh file by its extension (docs/api.md, "POST /v1/match"). */
export const MESH_TYPES = { obj: "model/obj", stl: "model/stl", ply: "model/x-ply", glb: "model/gltf-binary" };

export class ApiError extends Error {
  constructor(status, code, message) {
    super(`${status} ${code}: ${message}`);
    this.status = status;
    this.code = code;
  }
}

async function body(res) {
  const type = res.headers.get("content-type") || "";
  if (type.includes("msgpack")) return decode(new Uint8Array(await res.arrayBuffer()));
  if (type.includes("json")) return res.json();
  return res.text();
}

async function send(path, init) {
  const res = await fetch(path, init);
  if (!res.ok) {
    const b = await body(res).catch(() => null);
    const err = b && b.error ? b.error : { code: "http_error", message: res.statusText };
    throw new ApiError(res.status, err.code, err.message);
  }
  return res;
}

/** GET a JSON answer. */
export async function getJSON(path) {
  return body(await send(path, { headers: { Accept: "application/json" } }));
}

/** GET a msgpack answer, decoded (typed arrays keep raw bytes: see typed.js). */
export async function getMsgpack(path) {
  return body(await send(path, { headers: { Accept: MSGPACK } }));
}

/** GET a text answer (the Prometheus text of /metrics). */
export async function getText(path) {
  return (await send(path, {})).text();
}

/** The decoded payload blob of an entry (GET /v1/entries/{id}/physics, msgpack). */
export async function entryPhysics(id) {
  const res = await send(`/v1/entries/${id}/physics`, {});
  return decode(new Uint8Array(await res.arrayBuffer()));
}

/** POST /v1/match with a mesh file as the body; options in the query string; msgpack answer. */
export async function matchFile(bytes, ext, options) {
  const type = MESH_TYPES[ext];
  if (!type) throw new ApiError(415, "unsupported_media_type", `no mesh format for .${ext}`);
  const query = new URLSearchParams(options).toString();
  const res = await send(`/v1/match?${query}`, {
    method: "POST", body: bytes, headers: { "Content-Type": type, Accept: MSGPACK },
  });
  return body(res);
}

/** The URL of GET /v1/entries/{id}/sound (a WAV the browser plays). */
export function soundUrl(id, material, size) {
  return `/v1/entries/${id}/sound?` + new URLSearchParams({ material, size: String(size) }).toString();
}
