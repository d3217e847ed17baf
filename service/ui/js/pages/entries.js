// Entries: the database's entries a page at a time (GET /v1/entries), filtered by family, by
// a range of tet counts, by a range of lowest frequencies and, once a family is chosen, by ranges
// of its parameters (param=name:min:max); each row links to the entry's view.
import { getJSON } from "../api.js";
import { el, num, table } from "../dom.js";

export const PAGE = 25;
/** The filters of GET /v1/entries the page offers, kept in the URL's hash (with the repeated `param`). */
export const FILTERS = ["family", "min_tets", "max_tets", "min_hz", "max_hz"];

/** A `param=name:min:max` spec as [name, min, max] (the bounds as typed, "" when absent). */
function parseSpec(spec) {
  const hi = spec.lastIndexOf(":");
  const lo = spec.lastIndexOf(":", hi - 1);
  return lo > 0 ? [spec.slice(0, lo), spec.slice(lo + 1, hi), spec.slice(hi + 1)] : null;
}

/** The hash of the page for the filters, the parameter ranges ({name: [min, max]}) and the offset. */
function link(filter, ranges = {}, offset = 0) {
  const q = new URLSearchParams(Object.entries(filter).filter(([, v]) => v !== "" && v !== null && v !== undefined));
  for (const [name, [lo, hi]] of Object.entries(ranges)) if (lo !== "" || hi !== "") q.append("param", `${name}:${lo}:${hi}`);
  if (offset) q.set("offset", String(offset));
  return "#/entries" + (q.toString() ? "?" + q.toString() : "");
}

/** The parameters the page offers for the chosen family: the manifest's, the listed entries' and the filtered ones. */
function paramNames(family, info, page, ranges) {
  if (!family) return [];
  const names = [...((info.manifest.families || {})[family]?.params || [])];
  for (const e of page.entries) names.push(...Object.keys(e.params).filter((k) => typeof e.params[k] === "number"));
  names.push(...Object.keys(ranges));
  return [...new Set(names)];
}

export async function render(root, { params }) {
  const filter = Object.fromEntries(FILTERS.map((k) => [k, params.get(k) || ""]));
  const ranges = Object.fromEntries(params.getAll("param").map(parseSpec).filter(Boolean)
    .map(([name, lo, hi]) => [name, [lo, hi]]));
  const offset = Math.max(0, parseInt(params.get("offset") || "0", 10) || 0);
  const query = new URLSearchParams({ limit: String(PAGE), offset: String(offset), arrays: "lists" });
  for (const [k, v] of Object.entries(filter)) if (v) query.set(k, v);
  for (const spec of params.getAll("param")) query.append("param", spec);
  const [info, page] = await Promise.all([getJSON("/v1/info"), getJSON(`/v1/entries?${query}`)]);
  const input = (name, placeholder, value = filter[name], min = "0") => el("input", { id: `filter-${name}`, name,
    type: "number", min, step: "any", placeholder, value, size: 7, style: "width: 7em" });
  const names = paramNames(filter.family, info, page, ranges);
  const form = el("form", { id: "entries-filter", onsubmit: (e) => {
    e.preventDefault();
    const els = e.target.elements;
    location.hash = link(Object.fromEntries(FILTERS.map((k) => [k, els[k].value])),
      Object.fromEntries(names.map((n) => [n, [els[`param-${n}-min`].value, els[`param-${n}-max`].value]])));
  } },
    el("label", {}, "family ", el("select", { name: "family", id: "family-filter",
      onchange: (e) => { // another family: its own parameters, none filtered yet
        const els = e.target.form.elements;
        location.hash = link(Object.fromEntries(FILTERS.map((k) => [k, els[k].value])));
      } },
      el("option", { value: "" }, `every family (${info.entries})`),
      Object.entries(info.manifest.families || {}).map(([name, f]) =>
        el("option", { value: name, selected: name === filter.family }, `${name} (${f.count})`)))),
    el("label", {}, "tets ", input("min_tets", "min"), " – ", input("max_tets", "max")),
    el("label", {}, "lowest frequency (Hz) ", input("min_hz", "min"), " – ", input("max_hz", "max")),
    names.length ? el("span", { id: "param-filters" }, names.map((n) => el("label", { class: "param-filter" }, `${n} `,
      input(`param-${n}-min`, "min", (ranges[n] || ["", ""])[0], null), " – ",
      input(`param-${n}-max`, "max", (ranges[n] || ["", ""])[1], null)))) : null,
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
      el("button", { disabled: offset === 0, onclick: () => { location.hash = link(filter, ranges, Math.max(0, offset - PAGE)); } }, "previous"),
      el("button", { disabled: last >= page.total, onclick: () => { location.hash = link(filter, ranges, offset + PAGE); } }, "next")),
    el("p", { class: "muted" }, "Frequencies: the first four, Hz, of the normalized solid (volume 1 m³) in the database's material."),
    table(["id", "name", "family", "parameters", "frequencies (Hz)", "tets", "surface faces", "pieces"], rows,
      { id: "entries-table" }),
  );
  return null;
}
