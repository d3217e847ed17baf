// The console's router: #/database, #/entries[?family=&offset=], #/entries/{id}, #/match.
// Each page is a module whose render(root, params) returns a function that tears it down.
import { getJSON } from "./api.js";
import { errorBox } from "./dom.js";
import * as database from "./pages/database.js";
import * as entries from "./pages/entries.js";
import * as entry from "./pages/entry.js";
import * as match from "./pages/match.js";

const root = document.getElementById("page");
let teardown = null;

function route() {
  const [path, query] = (location.hash.slice(1) || "/database").split("?");
  const params = new URLSearchParams(query || "");
  const parts = path.split("/").filter(Boolean);
  if (parts[0] === "entries" && parts[1] !== undefined) return [entry, "entries", { id: parts[1], params }];
  if (parts[0] === "entries") return [entries, "entries", { params }];
  if (parts[0] === "match") return [match, "match", { params }];
  return [database, "database", { params }];
}

async function show() {
  if (teardown) teardown();
  teardown = null;
  root.replaceChildren();
  const [page, name, args] = route();
  for (const a of document.querySelectorAll("nav a")) a.classList.toggle("active", a.dataset.page === name);
  document.body.dataset.page = name;
  delete document.body.dataset.ready;
  try {
    teardown = await page.render(root, args);
    document.body.dataset.ready = name; // the page has its data (the browser tests wait for it)
  } catch (err) {
    root.append(errorBox(err));
    document.body.dataset.ready = "error";
  }
}

async function header() {
  const ready = await getJSON("/readyz");
  document.getElementById("db-ref").textContent =
    `${ready.database.name} ${ready.database.version.slice(0, 19)} (${ready.status})`;
}

window.addEventListener("hashchange", show);
header().catch((err) => { document.getElementById("db-ref").textContent = err.message; });
show();
