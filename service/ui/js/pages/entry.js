// Entry view: the metadata (GET /v1/entries/{id}) and the payload (GET /v1/entries/{id}/physics)
// in its normalized frame: surface, tet mesh, collision pieces and primitives (toggles), an
// animation of each mode with its frequency, and one hit's sound (GET /v1/entries/{id}/sound).
import { entryPhysics, getJSON, soundUrl } from "../api.js";
import { el, num, pairs, vec } from "../dom.js";
import { ModeAnimation, PERIOD } from "../modes.js";
import { pieces, primitives, solid, surfaceGeometry, tetEdges } from "../parts.js";
import { nested, typed } from "../typed.js";
import { Viewer } from "../viewer.js";

export const MATERIALS = ["steel", "iron", "aluminium", "glass", "ceramic", "wood", "plastic", "polycarbonate"];

/** A checkbox that shows or hides ``object``. */
export function toggle(label, object, on, id) {
  object.visible = on;
  return el("label", {}, el("input", { type: "checkbox", id, checked: on, onchange: (e) => { object.visible = e.target.checked; } }), " ", label);
}

/** A material select and a play button for the sound of ``id`` at ``size`` m. */
export function soundControls(id, size) {
  const material = el("select", { id: "sound-material" }, MATERIALS.map((m) => el("option", { value: m }, m)));
  const audio = el("audio", { id: "sound-audio", preload: "none" });
  const play = el("button", { id: "sound-play", onclick: () => {
    audio.src = soundUrl(id, material.value, size);
    audio.play();
  } }, "▶ play one hit");
  return el("div", { class: "controls" }, material, " ", play, audio,
    el("span", { class: "muted" }, ` entry ${id} at ${num(size)} m`));
}

export async function render(root, { id }) {
  const [entry, physics] = await Promise.all([getJSON(`/v1/entries/${id}?arrays=lists`), entryPhysics(id)]);
  const meta = entry.meta;
  const frequencies = Array.from(typed(physics.modes.frequencies_hz).values);
  const view = el("div", { class: "viewer", id: "entry-viewer" });
  const surface = solid(surfaceGeometry(physics.surface.vertices, physics.surface.faces), 0xd0d5dd);
  const edges = tetEdges(physics.tets.vertices, physics.tets.tets);
  const hulls = pieces(physics.collision);
  const prims = primitives(physics.collision);
  const animation = new ModeAnimation(physics, surface, edges);
  const modeLabel = el("span", { id: "mode-label" }, "at rest");
  const modeButtons = frequencies.map((f, i) => el("button", { class: "mode", "data-mode": i, onclick: (e) => {
    const again = animation.mode === i;
    animation.select(again ? null : i);
    for (const b of e.target.parentNode.children) b.classList.toggle("active", !again && b === e.target);
    modeLabel.textContent = again ? "at rest" : `mode ${i + 1}: ${num(f)} Hz (shown at one cycle per ${PERIOD} s)`;
  } }, `${i + 1}: ${num(f)} Hz`));
  const mass = physics.mass;
  root.append(
    el("h2", {}, `Entry `, el("span", { id: "entry-id" }, String(entry.entry_id)), ` — ${meta.name}`),
    el("div", { class: "row" },
      el("div", { class: "col" },
        view,
        el("div", { class: "controls" },
          toggle("surface", surface, true, "show-surface"), toggle("tet mesh", edges, false, "show-tets"),
          toggle(`collision pieces (${physics.collision.pieces.length}, ${physics.collision.method})`, hulls, false, "show-pieces"),
          toggle(`primitives (${physics.collision.primitives.length})`, prims, false, "show-primitives")),
        el("h3", {}, "Modes"), el("div", { id: "modes" }, modeButtons), el("p", {}, modeLabel),
        el("h3", {}, "Sound"), soundControls(entry.entry_id, 0.1)),
      el("div", { class: "card" }, el("h3", {}, "Metadata"), pairs([
        ["family", meta.family],
        ["parameters", Object.entries(meta.params).map(([k, v]) => `${k}=${num(v)}`).join(", ")],
        ["surface vertices, faces", `${meta.counts.surface_vertices}, ${meta.counts.surface_faces}`],
        ["tet vertices, tets", `${meta.counts.tet_vertices}, ${meta.counts.tets}`],
        ["collision pieces", meta.counts.pieces],
        ["material", `${physics.modes.material.name}, ${num(physics.modes.material.density)} kg/m³`],
        ["volume of the tets", num(mass.volume)],
        ["inertia", vec(nested(mass.inertia))],
        ["source volume", num(meta.source.volume)],
        ["payload", `${num(meta.payload_bytes)} bytes`],
        ["frequencies (Hz)", frequencies.map((f) => num(f)).join(", ")],
      ])),
    ),
  );
  const viewer = new Viewer(view);
  viewer.add(surface, edges, hulls, prims);
  viewer.fit([surface]);
  viewer.onFrame.push((t) => animation.tick(t));
  return () => viewer.dispose();
}
