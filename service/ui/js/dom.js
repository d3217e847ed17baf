// Small DOM and number-formatting helpers of the pages.

/** An element: el("td", {class: "num"}, "3.1", child, ...). */
export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== false && v !== null && v !== undefined) e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) e.append(c instanceof Node ? c : String(c));
  return e;
}

/** A table: a header row, then the rows (arrays of cells; a number is right-aligned). */
export function table(head, rows, attrs = {}) {
  const cell = (c) => (typeof c === "number" ? el("td", { class: "num" }, num(c)) : el("td", {}, c));
  return el("table", attrs, el("thead", {}, el("tr", {}, head.map((h) => el("th", {}, h)))),
    el("tbody", {}, rows.map((r) => el("tr", {}, r.map(cell)))));
}

/** A two-column table of [name, value] pairs, no header. */
export function pairs(list, attrs = {}) {
  const cell = (c) => el("td", {}, typeof c === "number" ? num(c) : c);
  return el("table", { class: "pairs", ...attrs },
    el("tbody", {}, list.map(([k, v]) => el("tr", {}, el("th", {}, k), cell(v)))));
}

/** A number in 4 significant digits (integers as they are). */
export function num(x, digits = 4) {
  if (x === null || x === undefined) return "";
  if (Number.isInteger(x)) return x.toLocaleString("en-US");
  if (x !== 0 && (Math.abs(x) < 1e-3 || Math.abs(x) >= 1e6)) return x.toExponential(digits - 1);
  return x.toPrecision(digits);
}

/** Bytes in B, kB, MB or GB (decimal). */
export function bytes(n) {
  const units = ["B", "kB", "MB", "GB", "TB"];
  let i = 0;
  while (n >= 1000 && i < units.length - 1) { n /= 1000; i += 1; }
  return `${i === 0 ? n : n.toFixed(1)} ${units[i]}`;
}

/** A vector or matrix (nested lists) in a compact text form. */
export function vec(v) {
  return Array.isArray(v[0]) ? v.map(vec).join(" ") : `[${v.map((x) => num(x)).join(", ")}]`;
}

/** The error box of a failed request (ApiError or any Error). */
export function errorBox(err) {
  return el("div", { class: "error", role: "alert" }, err.message || String(err));
}
