// Entries: the database's entries a page at a time (GET /v1/entries), filtered by family, by
// a range of tet counts and by a range of lowest frequencies; each row links to the entry's view.
import { getJSON } from "../api.js";
import { el, num, table } from "../dom.js";

export const PAGE = 25;
/** The filters of GET /v1/entries the page offers, kept in the URL's hash. */
export const FILTERS = ["family", "min_tets", "max_tets", "min_hz", "max_hz"];

function link(params) {
  const q = new URLSearchParams(Object.entries(params).filter(([, v]) => v !== "" && v !== null && v !== undefined && v !== 0));
  return "#/entries" + (q.toString() ? "?" + q.toString() : "");
}

export async function render(root, { params }) {
  const filter = Object.fromEntries(FILTERS.map((k) => [k, params.get(k) || ""]));
  const offset = Math.max(0, parseInt(params.get("offset") || "0", 10) || 0);
  const query = new URLSearchParams({ limit: String(PAGE), offset: String(offset), arrays: "lists" });
  for (const [k, v] of Object.entries(filter)) if (v) query.set(k, v);
  const [info, page] = await Promise.all([getJSON("/v1/info"), getJSON(`/v1/entries?${query}`)]);
  const input = (name, placeholder) => el("input", { id: `filter-${name}`, name, type: "number", min: "0",
    step: "any", placeholder, value: filter[name], size: 7, style: "width: 7em" });
  const form = el("form", { id: "entries-filter", onsubmit: (e) => {
    e.preventDefault();
    location.hash = link(Object.fromEntries(FILTERS.map((k) => [k, e.target.elements[k].value])));
  } },
    el("label", {}, "family ", el("select", { name: "family", id: "family-filter",
      onchange: (e) => e.target.form.requestSubmit() },
      el("option", { value: "" }, `every family (${info.entries})`),
      Object.entries(info.manifest.families || {}).map(([name, f]) =>
        el("option", { value: name, selected: name === filter.family }, `${name} (${f.count})`)))),
    el("label", {}, "tets ", input("min_tets", "min"), " – ", input("max_tets", "max")),
    el("label", {}, "lowest frequency (Hz) ", input("min_hz", "min"), " – ", input("max_hz", "max")),
    el("button", { type: "submit", id: "filter-apply" }, "filter"));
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
    el("div", { class: "controls" }, form),
    el("p", { class: "controls" },
      el("span", { id: "entries-range" }, `${page.total ? offset + 1 : 0}–${last} of `,
        el("span", { id: "entries-total" }, String(page.total))), " ",
      el("button", { disabled: offset === 0, onclick: () => { location.hash = link({ ...filter, offset: Math.max(0, offset - PAGE) }); } }, "previous"),
      el("button", { disabled: last >= page.total, onclick: () => { location.hash = link({ ...filter, offset: offset + PAGE }); } }, "next")),
    el("p", { class: "muted" }, "Frequencies: the first four, Hz, of the normalized solid (volume 1 m³) in the database's material."),
    table(["id", "name", "family", "parameters", "frequencies (Hz)", "tets", "surface faces", "pieces"], rows,
      { id: "entries-table" }),
  );
  return null;
}
