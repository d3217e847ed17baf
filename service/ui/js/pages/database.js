// Database: the database served (GET /v1/info, GET /readyz) and this worker's loads
// (GET /metrics: shapedb_database_swaps_total, shapedb_database_load_failures_total).
import { getJSON, getText } from "../api.js";
import { bytes, el, num, pairs, table } from "../dom.js";

/** The value of an unlabelled Prometheus sample ``name`` in the text exposition ``text``. */
function sample(text, name) {
  const line = text.split("\n").find((l) => l.startsWith(name + " "));
  return line === undefined ? null : Number(line.split(" ")[1]);
}

function when(seconds) {
  return new Date(seconds * 1000).toISOString().replace(".000", "");
}

export async function render(root) {
  const [info, ready, metrics] = await Promise.all([getJSON("/v1/info"), getJSON("/readyz"), getText("/metrics")]);
  const m = info.manifest;
  const report = m.report || {};
  const loads = sample(metrics, "shapedb_database_swaps_total");
  const refused = sample(metrics, "shapedb_database_load_failures_total");
  const families = Object.entries(m.families || {}).map(([name, f]) => {
    const r = (report.families || {})[name] || {};
    return [name, f.description || "", (f.params || []).join(", "), r.entries ?? f.count, r.failures ?? 0];
  });
  const timings = Object.entries(report.timings || {}).map(([stage, t]) => [stage, t.n, t.mean, t.max, t.sum]);
  const failures = (report.failures || []).map((f) => [f.id, f.name, f.family, f.stage, f.reason]);
  const variants = Object.entries(info.variants).map(([v, x]) => [v, x.entries, bytes(x.ram_bytes)]);
  root.append(
    el("h2", {}, "Database"),
    el("div", { class: "grid" },
      el("div", { class: "card" }, el("h3", {}, "Served"), pairs([
        ["name", el("span", { id: "db-name" }, info.database.name)],
        ["version", el("code", { id: "db-version" }, info.database.version)],
        ["status", ready.status],
        ["path", el("code", {}, info.path)],
        ["entries", el("span", { id: "db-entries" }, num(info.entries))],
        ["grid", info.grid],
        ["format, builder", `${m.format_version}, ${m.builder_version}`],
        ["material", m.material ? `${m.material.name} (${num(m.material.density)} kg/m³)` : ""],
        ["modes per entry", m.modes],
        ["created, completed", `${m.created} – ${m.completed}`],
        ["files", ready.files.state],
        ["corrupt entries read", ready.corrupt_count],
      ])),
      el("div", { class: "card" }, el("h3", {}, "Memory and disk"), pairs([
        ["descriptors in RAM", el("span", { id: "db-ram" }, bytes(info.descriptor_ram_bytes))],
        ["payloads on disk", el("span", { id: "db-payload" }, bytes(info.payload_disk_bytes))],
        ["payload bytes (build)", report.payload_bytes === undefined ? "" : bytes(report.payload_bytes)],
        ["LMDB reader slots", info.readers.slots],
      ]), el("h3", {}, "Indexes"), table(["variant", "entries", "RAM"], variants)),
      el("div", { class: "card" }, el("h3", {}, "Loads (this worker)"), pairs([
        ["databases loaded since start", el("span", { id: "db-loads" }, loads === null ? "" : num(loads))],
        ["swaps since start", el("span", { id: "db-swaps" }, num(Math.max(0, info.swaps - 1)))],
        ["loads refused", refused === null ? "" : num(refused)],
        ["loaded at", when(info.loaded_at)],
        ["load took", `${num(info.load_seconds)} s`],
        ["worker pid", info.pid],
        ["background build", info.build ? `${info.build.state} ${info.build.done ?? ""}/${info.build.total ?? ""}` : "none"],
      ])),
    ),
    el("h3", {}, "Entries per family"),
    table(["family", "description", "parameters", "entries", "failures"], families, { id: "db-families" }),
    el("h3", {}, "Build report"),
    pairs([["wall time", `${num(report.wall_seconds)} s`], ["workers", report.workers], ["backend", report.backend],
      ["tasks, entries, failures", `${m.tasks}, ${m.entries}, ${m.failures}`]]),
    el("h3", {}, "Stage timings (wall seconds)"),
    table(["stage", "n", "mean", "max", "sum"], timings),
    failures.length ? el("h3", {}, "Failures") : null,
    failures.length ? table(["id", "name", "family", "stage", "reason"], failures) : null,
  );
  return null;
}
