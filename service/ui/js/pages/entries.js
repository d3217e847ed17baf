// Entries: the database's entries a page at a time (GET /v1/entries?family=&limit=&offset=),
// filtered by family; each row links to the entry's view.
import { getJSON } from "../api.js";
import { el, num, table } from "../dom.js";

export const PAGE = 25;

function link(params) {
  const q = new URLSearchParams(Object.entries(params).filter(([, v]) => v !== "" && v !== null && v !== 0));
  return "#/entries" + (q.toString() ? "?" + q.toString() : "");
}

export async function render(root, { params }) {
  const family = params.get("family") || "";
  const offset = Math.max(0, parseInt(params.get("offset") || "0", 10) || 0);
  const query = new URLSearchParams({ limit: String(PAGE), offset: String(offset), arrays: "lists" });
  if (family) query.set("family", family);
  const [info, page] = await Promise.all([getJSON("/v1/info"), getJSON(`/v1/entries?${query}`)]);
  const select = el("select", { id: "family-filter", onchange: (e) => { location.hash = link({ family: e.target.value }); } },
    el("option", { value: "" }, `every family (${info.entries})`),
    Object.entries(info.manifest.families || {}).map(([name, f]) =>
      el("option", { value: name, selected: name === family }, `${name} (${f.count})`)));
  const rows = page.entries.map((e) => [
    el("a", { href: `#/entries/${e.entry_id}`, class: "entry-link" }, String(e.entry_id)),
    e.name, e.family,
    el("span", { class: "mono" }, Object.entries(e.params).map(([k, v]) => `${k}=${Number.isInteger(v) ? v : num(v, 3)}`).join(" ")),
    el("span", { class: "mono" }, (e.frequencies_hz || []).slice(0, 4).map((f) => num(f, 4)).join(", ")),
    e.counts.tets, e.counts.surface_faces, e.counts.pieces,
  ]);
  const last = Math.min(offset + page.entries.length, page.total);
  root.append(
    el("h2", {}, "Entries"),
    el("div", { class: "controls" }, el("label", {}, "family ", select), " ",
      el("span", { id: "entries-range" }, `${page.total ? offset + 1 : 0}–${last} of `,
        el("span", { id: "entries-total" }, String(page.total))), " ",
      el("button", { disabled: offset === 0, onclick: () => { location.hash = link({ family, offset: Math.max(0, offset - PAGE) }); } }, "previous"),
      el("button", { disabled: last >= page.total, onclick: () => { location.hash = link({ family, offset: offset + PAGE }); } }, "next")),
    el("p", { class: "muted" }, "Frequencies: the first four, Hz, of the normalized solid (volume 1 m³) in the database's material."),
    table(["id", "name", "family", "parameters", "frequencies (Hz)", "tets", "surface faces", "pieces"], rows,
      { id: "entries-table" }),
  );
  return null;
}
