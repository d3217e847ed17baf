// Match: a mesh file (dropped, chosen, or a sample) sent as the body of POST /v1/match
// (frame=query, the k best), shown with the adapted answer overlaid in the query's
// frame; distance, IoU, residual stretch, both rigid-body properties, the k best, the sound.
import { matchFile } from "../api.js";
import { el, errorBox, num, pairs, table, vec } from "../dom.js";
import { soup, voxelIoU } from "../iou.js";
import { extension, readMesh } from "../meshfile.js";
import { pieces, solid, surfaceGeometry } from "../parts.js";
import { nested, typed } from "../typed.js";
import { Viewer } from "../viewer.js";
import { soundControls, toggle } from "./entry.js";

/** Best entries listed. */
export const K = 5;
/** The samples shipped with the console (service/ui/samples, LICENSE.md there). */
export const SAMPLES = ["bunny.obj", "kuka_finger_base.stl", "wsg50_guide.stl"];
/** The SDK's limits of GET /v1/entries/{id}/sound's size, m. */
const SIZE_RANGE = [1e-4, 1e3];

/** The query's rigid-body properties (unit density) beside the adapted entry's, whose inertia
 * is divided by its density (the physics map's ``density``, the database material's). */
function massRows(query, ph) {
  const perUnit = nested(ph.mass.inertia).map((row) => row.map((x) => x / ph.density));
  return table(["", "query (its own)", "entry (adapted)"], [
    ["volume", query.volume, ph.mass.volume],
    ["centre", vec(nested(query.center)), vec(nested(ph.mass.center))],
    ["inertia", vec(nested(query.inertia)), vec(perUnit)],
  ], { id: "match-mass" });
}

function showResult(box, viewer, query, res) {
  const ph = res.physics;
  const answer = solid(surfaceGeometry(ph.surface.vertices, ph.surface.faces), 0xf08c00, 1);
  const shown = solid(query, 0x2f6fde, 0.45);
  const hulls = pieces(ph.collision);
  viewer.add(shown, answer, hulls);
  viewer.fit([shown, answer]);
  const iou = voxelIoU(soup(query), soup(answer.geometry));
  const ad = ph.adaptation;
  const size = Math.min(SIZE_RANGE[1], Math.max(SIZE_RANGE[0], res.scale));
  box.replaceChildren(
    el("div", { class: "controls" }, toggle("query (blue)", shown, true, "show-query"),
      toggle("answer (orange)", answer, true, "show-answer"), toggle("answer's collision pieces", hulls, false, "show-answer-pieces")),
    el("p", { class: "big" }, "entry ", el("a", { id: "match-entry-id", href: `#/entries/${res.entry_id}` }, String(res.entry_id))),
    pairs([
      ["distance", el("span", { id: "match-distance" }, num(res.distance))],
      ["IoU (voxels, in the browser)", el("span", { id: "match-iou" }, num(iou, 3))],
      ["residual stretch", el("span", { id: "match-residual" }, vec(ad.residual_stretch))],
      ["stretch applied", `${vec(ad.stretch)} (${ad.applied ? "applied" : ad.too_large ? "not applied: too large" : ad.too_far ? "not applied: too far" : "not applied"})`],
      ["index", `${res.kind}/${res.occupancy}, frame ${res.frame}`],
      ["scale L", num(res.scale)],
      ["flags", Object.entries(res.flags).filter(([, v]) => v).map(([k]) => k).join(", ") || "none"],
      ["search", `${res.search.entries_scanned} entries scanned, ${res.search.micros} µs`],
      [`frequencies (Hz, adapted, ${ph.modes.material.name} at ${num(ph.density)} kg/m³)`, Array.from(typed(ph.modes.frequencies_hz).values).slice(0, 6).map((f) => num(f)).join(", ")],
    ]),
    el("h3", {}, "Rigid body, unit density, in the query's frame"), massRows(res.query_mass, ph),
    el("h3", {}, `The ${res.hits.length} best`),
    table(["entry", "distance", "frame"], res.hits.map((h) => [
      el("a", { href: `#/entries/${h.entry_id}`, class: "hit" }, String(h.entry_id)), h.distance, h.frame]), { id: "match-hits" }),
    el("h3", {}, "Sound of the entry at the query's size"), soundControls(res.entry_id, size),
  );
  box.dataset.state = "done";
}

export async function render(root) {
  const view = el("div", { class: "viewer", id: "match-viewer" });
  const result = el("div", { id: "match-result", class: "card" }, el("span", { class: "muted" }, "no query yet"));
  const input = el("input", { type: "file", id: "match-file", accept: ".obj,.stl,.ply,.glb" });
  const drop = el("div", { class: "dropzone", id: "match-drop" },
    el("p", {}, "Drop an OBJ, STL, PLY or GLB file here, or choose one: ", input),
    el("p", {}, "Samples: ", SAMPLES.map((s) => el("button", { class: "sample", "data-sample": s,
      onclick: async () => run(s, await (await fetch(`/ui/samples/${s}`)).arrayBuffer()) }, s))));
  let viewer = null;

  async function run(name, bytes) {
    result.dataset.state = "running";
    result.replaceChildren(el("span", { class: "muted" }, `matching ${name}…`));
    if (viewer) viewer.dispose();
    viewer = new Viewer(view);
    try {
      const ext = extension(name);
      const [query, res] = await Promise.all([readMesh(bytes, ext), matchFile(bytes, ext,
        { frame: "query", k: String(K), include_physics: "true" })]);
      showResult(result, viewer, query, res);
    } catch (err) {
      result.replaceChildren(errorBox(err));
      result.dataset.state = "error";
    }
  }

  const take = (file) => file.arrayBuffer().then((b) => run(file.name, b));
  input.addEventListener("change", () => { if (input.files[0]) take(input.files[0]); });
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => {
    e.preventDefault();
    drop.classList.remove("over");
    if (e.dataTransfer.files[0]) take(e.dataTransfer.files[0]);
  });
  root.append(el("h2", {}, "Match"), drop, el("div", { class: "row" }, view, result));
  return () => { if (viewer) viewer.dispose(); };
}
