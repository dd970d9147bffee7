// simwire workbench page: plain ES2020 module, no build step.  The HTTP API it uses is the
// workbench contract (GET /api/diagrams, /api/diagram, POST /api/run + SSE events, /api/save,
// /api/linearize, /api/rlocus, /api/rlocus/point, /api/design, /api/apply-gains,
// /api/export-fmu, /api/report, /api/tune).  Plots: the vendored uPlot (window.uPlot).
/* global uPlot */

// ----------------------------------------------------------------------------- basics
const $ = (id) => document.getElementById(id);
const el = (tag, attrs = {}, ...children) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
};

// The token arrives in the address (?token=); the server also set an HttpOnly cookie.  It is
// kept in memory and sent as a header, then removed from the address bar.
const params = new URLSearchParams(location.search);
const TOKEN = params.get("token") || sessionStorage.getItem("simwire_token") || "";
if (params.get("token")) {
  sessionStorage.setItem("simwire_token", TOKEN);
  params.delete("token");
  const rest = params.toString();
  history.replaceState(null, "", location.pathname + (rest ? "?" + rest : "") + location.hash);
}

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

async function api(path, body, method) {
  const opts = { method: method || (body === undefined ? "GET" : "POST"), headers: {}, credentials: "same-origin" };
  if (TOKEN) opts.headers["X-Simwire-Token"] = TOKEN;
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const resp = await fetch(path, opts);
  let data = null;
  try { data = await resp.json(); } catch (_) { data = null; }
  if (!resp.ok) throw new ApiError(resp.status, (data && data.error) || `${resp.status} ${resp.statusText}`);
  return data;
}

function withToken(url) {
  return TOKEN ? url + (url.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(TOKEN) : url;
}

function showError(err) {
  const bar = $("error-bar");
  bar.textContent = "";
  bar.append(el("span", { text: String(err && err.message ? err.message : err) }), " ",
    el("button", { type: "button", text: "×", onclick: () => { bar.hidden = true; } }));
  bar.hidden = false;
  console.error(err);
}
const clearError = () => { $("error-bar").hidden = true; };

// wrap a handler: errors go to the error bar
const guard = (fn) => async (...args) => {
  try { clearError(); return await fn(...args); } catch (err) { showError(err); }
};

const fmt = (v, digits = 4) => {
  if (v === null || v === undefined || (typeof v === "number" && !Number.isFinite(v))) return "–";
  if (typeof v !== "number") return String(v);
  if (v === 0) return "0";
  const a = Math.abs(v);
  return a >= 1e5 || a < 1e-3 ? v.toExponential(digits - 1) : String(Number(v.toPrecision(digits)));
};
const complexText = ([re, im], digits = 5) => {
  if (Math.abs(im) < 1e-12 * Math.max(1, Math.abs(re))) return fmt(re, digits);
  return `${fmt(re, digits)} ${im < 0 ? "−" : "+"} ${fmt(Math.abs(im), digits)}j`;
};
const textOf = (v) => (v === null || v === undefined ? "" : typeof v === "string" ? v : JSON.stringify(v));
const optionalText = (id) => { const v = $(id).value.trim(); return v === "" ? null : v; };
const numberOrNull = (v) => (typeof v === "number" && Number.isFinite(v) ? v : null);

// ----------------------------------------------------------------------------- state
const state = {
  folder: "",
  diagrams: [],
  path: null,             // current diagram path
  diagram: null,          // its /api/diagram answer
  crumbs: [],             // [{name, path}] of the opened diagram and its parents
  overrides: {},          // path -> {key: text}
  selected: null,         // inspected block name
  run: null,              // {id, es, label, data, signature}
  history: [],            // earlier runs: [{label, time, signals}]
  scopes: new Map(),      // signal -> {plot, signature, box}
  rl: null,               // root-locus answer
  rlPoint: null,          // last /api/rlocus/point answer
  design: null,
  plots: {},              // other uPlot instances by name
};
const overrides = () => (state.overrides[state.path] = state.overrides[state.path] || {});

// ----------------------------------------------------------------------------- tabs
function showTab(name) {
  for (const b of document.querySelectorAll("#tabs button")) b.classList.toggle("active", b.dataset.tab === name);
  for (const v of document.querySelectorAll(".view")) v.classList.toggle("active", v.id === "view-" + name);
  document.body.dataset.tab = name;
  requestAnimationFrame(resizePlots);
  if (name === "diagram") requestAnimationFrame(fitSvg);
  if (name === "analysis" && state.rl) drawLocus();
}
for (const b of document.querySelectorAll("#tabs button")) b.addEventListener("click", () => showTab(b.dataset.tab));

function resizePlots() {
  for (const s of state.scopes.values()) fitPlot(s.plot, s.box);
}
function fitPlot(plot, box, height) {
  if (!plot || !box || !box.clientWidth) return;
  const w = Math.max(300, box.clientWidth - 4);
  if (Math.abs(plot.width - w) > 2) plot.setSize({ width: w, height: height || plot.height });
}
window.addEventListener("resize", () => { resizePlots(); if (state.rl) drawLocus(); });

// ----------------------------------------------------------------------------- diagram list
async function loadDiagrams() {
  const data = await api("/api/diagrams");
  state.folder = data.folder;
  state.diagrams = data.diagrams;
  $("folder").textContent = data.folder;
  renderDiagramList();
  const wanted = params.get("diagram");
  const first = state.diagrams.find((d) => d.path === wanted || d.name === wanted)
    || state.diagrams.find((d) => d.source === "folder");
  if (first) await openDiagram(first.path, true);
}

function renderDiagramList() {
  const ul = $("diagram-list");
  ul.textContent = "";
  for (const d of state.diagrams) {
    ul.append(el("li", {
      "data-path": d.path, class: d.path === (state.crumbs[0] && state.crumbs[0].path) ? "active" : null,
      title: d.path, onclick: guard(() => openDiagram(d.path, true)),
    }, el("span", { text: d.name }), el("span", { class: "src", text: d.source === "shipped" ? "shipped" : "" })));
  }
}

// ----------------------------------------------------------------------------- diagram view
async function openDiagram(path, top) {
  document.body.dataset.loading = path;
  const pane = $("diagram-svg");
  const note = el("p", { class: "muted loading", text: `loading ${path}…` });
  if (!state.diagram) pane.replaceChildren(note);
  let data;
  try {
    data = await api("/api/diagram?path=" + encodeURIComponent(path));
  } finally {
    delete document.body.dataset.loading;
    note.remove();
  }
  state.path = path;
  state.diagram = data;
  state.selected = null;
  if (top) state.crumbs = [];
  const at = state.crumbs.findIndex((c) => c.path === path);
  if (at >= 0) state.crumbs = state.crumbs.slice(0, at + 1);
  else state.crumbs.push({ name: data.name, path });
  renderDiagramList();
  renderCrumbs();
  renderDiagram();
  renderInspector();
  renderOverrides();
  fillAnalysisSelects();
  $("run-button").disabled = false;
  $("run-top").disabled = false;
  document.body.dataset.diagram = path;
}

function renderCrumbs() {
  const c = $("crumbs");
  c.textContent = "";
  state.crumbs.forEach((crumb, i) => {
    if (i) c.append(" › ");
    if (i === state.crumbs.length - 1) c.append(el("span", { text: crumb.name }), el("span", { class: "muted small path", text: `  ${crumb.path}` }));
    else c.append(el("a", { text: crumb.name, onclick: guard(() => openDiagram(crumb.path, false)) }));
  });
}

const blockByName = (name) => (state.diagram ? state.diagram.blocks.find((b) => b.name === name) : null);

function blockElements(svg) {
  const out = new Map();
  for (const e of svg.querySelectorAll("[data-block], [id^='block-'], [id^='block:']")) {
    const name = e.getAttribute("data-block") || e.id.slice(6);
    if (name && !out.has(name)) out.set(name, e);
  }
  return out;
}

function renderDiagram() {
  const d = state.diagram;
  $("diagram-description").textContent = d.description || "";
  const box = $("diagram-svg");
  if (d.svg) box.innerHTML = d.svg;
  else {  // no drawing (the diagram has problems): its blocks as plain boxes, so they can be marked
    box.textContent = "";
    box.append(el("p", { class: "muted small", text: "No drawing: the diagram does not load as it is. Its blocks, without wires:" }));
    box.insertAdjacentHTML("beforeend", fallbackSvg(d.blocks || []));
  }
  const svg = box.querySelector("svg");
  fitSvg();
  state.blockEls = svg ? blockElements(svg) : new Map();
  for (const [name, e] of state.blockEls) { e.classList.add("wb-block"); e.dataset.wbName = name; }
  // problems: red outline and tooltip on their blocks, a list with line numbers
  const problems = d.problems || [];
  const byBlock = new Map();
  for (const p of problems) if (p.block) byBlock.set(p.block, [...(byBlock.get(p.block) || []), p]);
  for (const [name, list] of byBlock) {
    const e = state.blockEls.get(name);
    if (!e) continue;
    e.classList.add("wb-problem");
    e.dataset.problem = list.map((p) => p.message).join("\n");
    const title = document.createElementNS("http://www.w3.org/2000/svg", "title");
    title.textContent = e.dataset.problem;
    e.prepend(title);
  }
  $("problems-box").hidden = problems.length === 0;
  const ul = $("problems");
  ul.textContent = "";
  for (const p of problems) {
    const where = [p.block, p.port].filter(Boolean).join(".");
    ul.append(el("li", { "data-block": p.block || null, onclick: () => p.block && selectBlock(p.block) },
      el("span", { class: "line", text: p.line ? `line ${p.line}` : "" }),
      where ? el("b", { text: where + ": " }) : null, p.message));
  }
  $("time-stop").value = textOf(overrides()["time.stop"] ?? (d.time && d.time.stop));
  $("time-step").value = textOf(overrides()["time.step"] ?? (d.time && d.time.step));
  markChanged($("time-stop"));
  markChanged($("time-step"));
}

function fallbackSvg(blocks) {
  const esc = (t) => String(t).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  const w = 130, h = 54, gap = 18, per = 5;
  const rows = Math.max(1, Math.ceil(blocks.length / per));
  const width = Math.min(blocks.length, per) * (w + gap) + gap;
  const parts = blocks.map((b, i) => {
    const x = gap + (i % per) * (w + gap), y = gap + Math.floor(i / per) * (h + gap);
    return `<g data-block="${esc(b.name)}"><rect x="${x}" y="${y}" width="${w}" height="${h}" rx="3" style="fill:#ffffff;stroke:#333;stroke-width:1.3"/>`
      + `<text x="${x + w / 2}" y="${y + 22}" text-anchor="middle" font-weight="bold" font-size="13">${esc(b.name)}</text>`
      + `<text x="${x + w / 2}" y="${y + 40}" text-anchor="middle" font-style="italic" font-size="11" fill="#555">${esc(b.type)}</text></g>`;
  });
  return `<svg xmlns="http://www.w3.org/2000/svg" width="${width}" height="${rows * (h + gap) + gap}" viewBox="0 0 ${width} ${rows * (h + gap) + gap}">${parts.join("")}</svg>`;
}

// the drawing fills the pane's width, enlarged up to 1.6x (a small diagram) or scrolled (a large one)
function fitSvg() {
  const box = $("diagram-svg"), svg = box.querySelector("svg");
  if (!svg || !box.clientWidth) return;
  const vb = svg.viewBox && svg.viewBox.baseVal;
  const natural = vb && vb.width ? vb.width * (String(svg.getAttribute("width") || "").endsWith("pt") ? 4 / 3 : 1) : svg.getBoundingClientRect().width;
  if (!natural) return;
  const scale = Math.min((box.clientWidth - 20) / natural, 1.6);
  svg.style.width = `${Math.max(natural * Math.max(scale, 0.5), 200)}px`;
  svg.style.height = "auto";
  svg.style.maxWidth = "none";
}
window.addEventListener("resize", fitSvg);

// hit-test by the blocks' screen boxes: the labels drawn over a block belong to it too
function blockAt(x, y) {
  let best = null, area = Infinity;
  for (const [name, e] of state.blockEls || []) {
    const r = e.getBoundingClientRect();
    if (x >= r.left && x <= r.right && y >= r.top && y <= r.bottom && r.width * r.height < area) {
      best = name; area = r.width * r.height;
    }
  }
  return best;
}

let hovered = null;
$("diagram-svg").addEventListener("mousemove", (ev) => {
  const name = blockAt(ev.clientX, ev.clientY);
  if (name !== hovered) {
    if (hovered && state.blockEls.get(hovered)) state.blockEls.get(hovered).classList.remove("wb-hover");
    hovered = name;
    if (name && state.blockEls.get(name)) state.blockEls.get(name).classList.add("wb-hover");
  }
  $("diagram-svg").style.cursor = name ? "pointer" : "default";
  const tip = $("tooltip");
  const msg = name && state.blockEls.get(name).dataset.problem;
  if (msg) {
    tip.textContent = msg;
    tip.style.left = ev.clientX + 14 + "px";
    tip.style.top = ev.clientY + 14 + "px";
    tip.hidden = false;
  } else tip.hidden = true;
});
$("diagram-description").addEventListener("click", () => $("diagram-description").classList.toggle("open"));
$("diagram-description").title = "click to show all / less";
$("diagram-svg").addEventListener("mouseleave", () => { $("tooltip").hidden = true; });
$("diagram-svg").addEventListener("click", guard(async (ev) => {
  const name = blockAt(ev.clientX, ev.clientY);
  if (!name) return;
  const b = blockByName(name);
  if (b && b.subdiagram) { await openDiagram(b.subdiagram, false); return; }
  selectBlock(name);
}));

function selectBlock(name) {
  state.selected = name;
  for (const [n, e] of state.blockEls || []) e.classList.toggle("wb-selected", n === name);
  renderInspector();
}

// ----------------------------------------------------------------------------- inspector
function baseline(key) {
  if (key === "time.stop" || key === "time.step") {
    const t = state.diagram && state.diagram.time;
    return textOf(t && t[key.slice(5)]);
  }
  const dot = key.lastIndexOf(".");
  const b = blockByName(key.slice(0, dot));
  const p = b && b.params.find((q) => q.name === key.slice(dot + 1));
  return p && p.value !== null && p.value !== undefined ? textOf(p.value) : "";
}

function defaultText(key) {
  const dot = key.lastIndexOf(".");
  const b = blockByName(key.slice(0, dot));
  const p = b && b.params.find((q) => q.name === key.slice(dot + 1));
  return p ? textOf(p.default) : "";
}

function markChanged(input) {
  input.classList.toggle("changed", Object.prototype.hasOwnProperty.call(overrides(), input.dataset.key));
}

function commitField(input) {
  const key = input.dataset.key;
  const text = input.value.trim();
  if (text === "" || text === baseline(key) || (input.tagName === "SELECT" && baseline(key) === "" && text === defaultText(key))) delete overrides()[key];
  else overrides()[key] = text;
  markChanged(input);
  renderOverrides();
}

function renderInspector() {
  const b = state.selected && blockByName(state.selected);
  $("inspector-empty").hidden = !!b;
  $("inspector-body").hidden = !b;
  document.body.dataset.inspected = b ? b.name : "";
  if (!b) return;
  $("inspector-title").textContent = b.name;
  $("inspector-type").textContent = `${b.type}${b.kind ? " · " + b.kind : ""}`;
  $("inspector-doc").textContent = b.doc || "";
  $("open-subdiagram").hidden = !b.subdiagram;
  const ports = $("inspector-ports").tBodies[0];
  ports.textContent = "";
  for (const [dir, list] of [["in", b.inputs || []], ["out", b.outputs || []]]) {
    for (const p of list) {
      ports.append(el("tr", {}, el("td", { text: dir }), el("td", { class: "mono", text: p.name }),
        el("td", { text: textOf(p.width ?? "inherit") }), el("td", { text: p.unit || "" })));
    }
  }
  if (!ports.children.length) ports.append(el("tr", {}, el("td", { colspan: 4, class: "muted", text: "no ports" })));
  const rows = $("inspector-params").tBodies[0];
  rows.textContent = "";
  for (const p of b.params || []) {
    const key = `${b.name}.${p.name}`;
    const current = overrides()[key] ?? (p.value === null || p.value === undefined ? "" : textOf(p.value));
    let input;
    if (Array.isArray(p.choices) && p.choices.length) {  // one of a few: a drop-down
      input = el("select", { class: "param-input", "data-key": key, id: `param-${key}`, name: key });
      const options = p.choices.map(textOf);
      if (current !== "" && !options.includes(current)) options.push(current);  // an expression: kept
      if (current === "" && !options.includes(textOf(p.default))) input.append(el("option", { value: "", text: "" }));
      for (const o of options) input.append(el("option", { value: o, text: o === textOf(p.default) ? `${o} (default)` : o }));
      input.value = current !== "" ? current : textOf(p.default);
    } else {
      input = el("input", {
        class: "param-input", "data-key": key, id: `param-${key}`, name: key,
        placeholder: p.value === null || p.value === undefined ? textOf(p.default) : "",
      });
      input.value = current;
    }
    bindField(input);
    markChanged(input);
    rows.append(el("tr", { title: p.doc || "" },
      el("td", { class: "name", text: p.name }), el("td", {}, input), el("td", { text: p.kind || "" }),
      el("td", { text: p.unit || "" }), el("td", { class: "default", text: textOf(p.default), title: textOf(p.default) })));
  }
  if (!rows.children.length) rows.append(el("tr", {}, el("td", { colspan: 5, class: "muted", text: "no parameters" })));
}

function bindField(input) {
  input.addEventListener("change", () => commitField(input));
  input.addEventListener("keydown", (ev) => { if (ev.key === "Enter") { commitField(input); input.blur(); } });
}
bindField($("time-stop"));
bindField($("time-step"));
$("open-subdiagram").addEventListener("click", guard(async () => {
  const b = blockByName(state.selected);
  if (b && b.subdiagram) await openDiagram(b.subdiagram, false);
}));

function renderOverrides() {
  const ul = $("override-list");
  ul.textContent = "";
  const entries = Object.entries(overrides());
  if (!entries.length) ul.append(el("li", { class: "empty", text: "none" }));
  for (const [k, v] of entries) {
    ul.append(el("li", { "data-key": k }, el("span", { text: `${k} = ${v}` }),
      el("button", { type: "button", title: "remove", text: "×", onclick: () => removeOverride(k) })));
  }
  $("save-file").disabled = !entries.length || !state.path;
}

function removeOverride(key) {
  delete overrides()[key];
  for (const input of document.querySelectorAll(".param-input")) {
    if (input.dataset.key === key) {
      input.value = baseline(key);
      if (input.tagName === "SELECT" && input.value === "" && baseline(key) === "") input.value = defaultText(key);
      markChanged(input);
    }
  }
  renderOverrides();
}

// ----------------------------------------------------------------------------- diff dialog
function showDiff(title, diff, onConfirm) {
  $("diff-title").textContent = title;
  const pre = $("diff-text");
  pre.textContent = "";
  for (const line of (diff || "(no change)").split("\n")) {
    const cls = line.startsWith("+") && !line.startsWith("+++") ? "add" : line.startsWith("-") && !line.startsWith("---") ? "del" : null;
    pre.append(el("span", { class: cls, text: line }), "\n");
  }
  const dlg = $("diff-dialog");
  $("diff-confirm").onclick = guard(async () => { dlg.close(); await onConfirm(); });
  $("diff-cancel").onclick = () => dlg.close();
  dlg.showModal();
}

$("save-file").addEventListener("click", guard(async () => {
  const body = { path: state.path, overrides: { ...overrides() }, confirm: false };
  const preview = await api("/api/save", body);
  showDiff(`Save to ${state.path}`, preview.diff, async () => {
    await api("/api/save", { ...body, confirm: true });
    state.overrides[state.path] = {};
    await openDiagram(state.path, false);
  });
}));

// ----------------------------------------------------------------------------- runs and scopes
const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#bcbd22", "#7f7f7f"];
const HISTORY_COLORS = ["#9aa5b1", "#b7a57a", "#9db89a", "#b39ab8", "#c3a08b"];
const MAX_HISTORY = 5;

function setStatus(status, text) {
  const s = $("run-status");
  s.dataset.status = status;
  s.textContent = text || status;
}

$("run-button").addEventListener("click", guard(startRun));
$("run-top").addEventListener("click", guard(startRun));
$("stop-button").addEventListener("click", guard(async () => {
  if (state.run) { await api(`/api/run/${encodeURIComponent(state.run.id)}/stop`, {}); setStatus("stopping", "stopping…"); }
}));
$("overlay").addEventListener("change", () => { if (state.run && state.run.data) renderScopes(state.run.data, true, state.run.id); });
$("envelope").addEventListener("change", () => { if (state.run && state.run.data) renderScopes(state.run.data, true, state.run.id); });
$("clear-history").addEventListener("click", () => {
  state.history = [];
  if (state.run && state.run.data) renderScopes(state.run.data, true, state.run.id);
});

async function startRun() {
  if (!state.path) return;
  if (state.run && state.run.es) state.run.es.close();
  const body = { path: state.path, overrides: { ...overrides() } };
  const sweep = $("sweep").value.split("\n").map((s) => s.trim()).filter(Boolean);
  if (sweep.length) body.sweep = sweep;
  const started = performance.now();
  document.body.dataset.runStartedAt = String(started);
  delete document.body.dataset.renderedAt;
  delete $("run-status").dataset.renderedAt;
  showTab("run");
  $("progress-bar").style.width = "0%";
  setStatus("starting", "starting…");
  const answer = await api("/api/run", body);
  const label = Object.entries(body.overrides).map(([k, v]) => `${k}=${v}`).join(", ") || "defaults";
  state.runCount = (state.runCount || 0) + 1;
  state.run = { id: answer.run, short: `run ${state.runCount}`, label: `run ${state.runCount}${sweep.length ? " sweep" : ""} (${label})`, data: null, done: false };
  $("run-meta").textContent = `${state.run.label} · ${answer.run}`;
  $("run-status").dataset.run = answer.run;
  setStatus(answer.queued ? "queued" : "running", answer.queued ? `queued (${answer.queued} ahead)` : "running");
  $("stop-button").disabled = false;
  $("run-button").disabled = true;
  $("run-top").disabled = true;
  clearMetrics();
  listen(state.run);
}

function listen(run) {
  const es = new EventSource(withToken(`/api/run/${encodeURIComponent(run.id)}/events`));
  run.es = es;
  es.addEventListener("progress", (ev) => {
    const p = JSON.parse(ev.data);
    $("progress-bar").style.width = `${Math.max(0, Math.min(1, p.fraction)) * 100}%`;
    if (!run.done) setStatus("running", `running  t = ${fmt(p.t, 4)} s`);
  });
  es.addEventListener("data", (ev) => {
    if (state.run !== run) return;
    run.data = JSON.parse(ev.data);
    renderScopes(run.data, false, run.id);
  });
  es.addEventListener("convergence", () => {});
  es.addEventListener("done", (ev) => {
    es.close();
    if (state.run !== run) return;
    const d = JSON.parse(ev.data);
    run.done = true;
    $("progress-bar").style.width = d.status === "completed" ? "100%" : $("progress-bar").style.width;
    $("stop-button").disabled = true;
    $("run-button").disabled = false;
    $("run-top").disabled = false;
    const meta = d.meta || {};
    $("run-meta").textContent = [run.label, run.id, meta.wall_time_s !== undefined ? `wall ${fmt(meta.wall_time_s, 3)} s` : null,
      meta.steps_done !== undefined ? `${meta.steps_done} steps` : null, meta.t_end !== undefined ? `t_end ${fmt(meta.t_end, 4)} s` : null,
      meta.batch > 1 ? `${meta.batch} members` : null, d.reason ? `reason: ${d.reason}` : null].filter(Boolean).join(" · ");
    if (run.data) renderScopes(run.data, true, run.id);
    showMetrics(d.metrics || {});
    setStatus(d.status, d.status + (d.reason && d.status !== "completed" ? `: ${d.reason}` : ""));
    if (run.data) {
      state.history.unshift({ label: run.short, time: run.data.time, signals: run.data.signals });
      state.history = state.history.slice(0, MAX_HISTORY);
    }
    // the page's "fully plotted" instant, after the browser painted the final frame
    requestAnimationFrame(() => requestAnimationFrame(() => {
      const now = String(performance.now());
      document.body.dataset.renderedAt = now;
      $("run-status").dataset.renderedAt = now;
    }));
  });
  es.onerror = () => {
    if (run.done || state.run !== run) { es.close(); return; }
    if (es.readyState === EventSource.CLOSED) {
      setStatus("failed", "lost the event stream");
      $("run-button").disabled = false;
    }
  };
}

function clearMetrics() {
  for (const m of document.querySelectorAll("#scopes .metrics")) m.textContent = "";
}

function sameTimes(a, b) {
  if (a.length !== b.length) return false;
  for (let i = 0; i < a.length; i += Math.max(1, a.length >> 4)) if (a[i] !== b[i]) return false;
  return a[a.length - 1] === b[b.length - 1];
}

// a batch of more than this many members (or the "envelope" box ticked) is drawn as its
// envelope: min..max band, p5..p95 band, the median; the members thin and faint (hidden
// when the server sent only some of them)
const ENVELOPE_FROM = 10;
const BAND = { outer: "rgba(31, 119, 180, 0.13)", inner: "rgba(31, 119, 180, 0.30)", edge: "rgba(31, 119, 180, 0.45)", median: "#0b3c66", member: "rgba(70, 80, 95, 0.28)" };

function envelopeOf(signal, data) {
  const env = data.envelope && data.envelope[signal];
  if (!env || !(data.batch > 1)) return null;
  return data.batch > ENVELOPE_FROM || $("envelope").checked ? env : null;
}

// aligned data and series of one signal's scope: the current run's members (and envelope),
// then earlier runs; ``bands``: uPlot's fills between series (indices count time as 0)
function scopeTable(signal, data) {
  const members = data.signals[signal] || [];
  const series = [];
  const env = envelopeOf(signal, data);
  const tables = [[data.time, ...members]];
  const ids = Array.isArray(data.members) ? data.members : null;
  const bands = [];
  if (env) {
    const shown = members.length >= data.batch;  // all sent (<= 64): faint; else hidden
    members.forEach((_, m) => series.push({
      label: m === 0 ? `${data.batch} members` : `member ${ids && ids[m] !== undefined ? ids[m] : m}`,
      stroke: BAND.member, width: 0.7, show: shown, group: "members",
      value: m === 0 ? () => (shown ? `${members.length} drawn` : `${members.length} sent`) : undefined,
    }));
    const base = members.length + 1;
    tables[0].push(env.max, env.min, env.p95, env.p5, env.p50);
    series.push({ label: "max", stroke: BAND.edge, width: 0.6 }, { label: "min", stroke: BAND.edge, width: 0.6 },
      { label: "p95", stroke: BAND.edge, width: 0.6, dash: [3, 3] }, { label: "p5", stroke: BAND.edge, width: 0.6, dash: [3, 3] },
      { label: "median", stroke: BAND.median, width: 2 });
    bands.push({ series: [base, base + 1], fill: BAND.outer }, { series: [base + 2, base + 3], fill: BAND.inner });
  } else {
    members.forEach((_, m) => series.push({
      label: members.length > 1 ? `member ${ids && ids[m] !== undefined ? ids[m] : m}` : "this run",
      stroke: PALETTE[m % PALETTE.length], width: 1.6,
    }));
  }
  if ($("overlay").checked) {
    state.history.forEach((h, i) => {
      const hm = (h.signals[signal] || []).slice(0, 10);
      if (!hm.length) return;
      tables.push([h.time, ...hm]);
      hm.forEach((_, m) => series.push({
        label: `${h.label}${hm.length > 1 ? " #" + m : ""}`, stroke: HISTORY_COLORS[i % HISTORY_COLORS.length],
        width: 1.2, dash: [5, 4], spanGaps: true,
      }));
    });
  }
  let aligned;
  if (tables.length === 1) aligned = tables[0];
  else if (tables.every((t) => sameTimes(t[0], data.time))) aligned = [data.time, ...tables.flatMap((t) => t.slice(1))];
  else aligned = uPlot.join(tables);
  return { aligned, series, bands, envelope: !!env };
}

// the members' legend rows but the first ("N members") hidden; toggling it toggles them all
function groupMembers(plot) {
  const rows = plot.root.querySelectorAll(".u-legend .u-series");
  plot.series.forEach((x, i) => {
    if (x.group === "members" && !x.label.endsWith(" members") && rows[i]) rows[i].style.display = "none";
  });
}
function onSetSeries(u, i, opts) {
  const x = u.series[i];
  if (!x || x.group !== "members" || !x.label.endsWith(" members") || u._grouping || !opts || opts.show === undefined) return;
  u._grouping = true;
  try {
    u.batch(() => u.series.forEach((y, j) => { if (y.group === "members" && j !== i && y.show !== x.show) u.setSeries(j, { show: x.show }); }));
  } finally { u._grouping = false; }
}

function renderScopes(data, final, runId) {
  const container = $("scopes");
  const names = Object.keys(data.signals || {});
  const span = Array.isArray(data.span) && data.span.length === 2 && data.span[1] > data.span[0] ? data.span : null;
  for (const [name, s] of state.scopes) {
    if (!names.includes(name)) { s.plot.destroy(); s.box.remove(); state.scopes.delete(name); }
  }
  for (const name of names) {
    const { aligned, series, bands, envelope } = scopeTable(name, data);
    const signature = series.map((s) => s.label).join("|") + (envelope ? "|envelope" : "");
    let s = state.scopes.get(name);
    if (!s) {
      const unit = (data.units || {})[name] || (data.units || {})[name.replace(/\[\d+\]$/, "")] || "";
      const box = el("div", { class: "scope", "data-signal": name },
        el("h4", {}, name, unit ? el("span", { class: "unit", text: ` [${unit}]` }) : null),
        el("div", { class: "plot-holder" }),
        el("div", { class: "metrics", id: `metrics-${name}` }));
      container.append(box);
      s = { box, plot: null, signature: null, unit, span: null, runId: null };
      state.scopes.set(name, s);
    }
    // the time axis: the run's start .. stop from its first data on (a run fills the scope
    // left to right); a zoom (drag) stays while data arrives; double-click: back to it
    const newRun = runId !== undefined && s.runId !== runId;
    s.runId = runId;
    s.span = span;
    if (s.signature !== signature) {
      if (s.plot) s.plot.destroy();
      const holder = s.box.querySelector(".plot-holder");
      holder.textContent = "";
      const width = Math.max(300, (s.box.clientWidth || 560) - 18);
      s.plot = new uPlot({
        width, height: 230,
        scales: { x: { time: false, auto: !span, range: (u, min, max) => (s.span && (min === null || max === null) ? [s.span[0], s.span[1]] : [min, max]) } },
        cursor: { drag: { x: true, y: false, setScale: true } },
        legend: { live: true },
        bands,
        hooks: { setSeries: [onSetSeries] },
        series: [{ label: "t (s)", value: (u, v) => (v === null || v === undefined ? "–" : fmt(v, 5)) },
          ...series.map((x) => ({ ...x, value: x.value || ((u, v) => (v === null || v === undefined ? "–" : fmt(v, 5))) }))],
        axes: [{ label: "time (s)", size: 40 }, { label: s.unit || "", size: 60 }],
      }, aligned, holder);
      // after uPlot's own double-click (which resets to the data's extent): the run's span
      s.plot.over.addEventListener("dblclick", () => { if (s.span) s.plot.setScale("x", { min: s.span[0], max: s.span[1] }); });
      if (envelope) groupMembers(s.plot);
      s.signature = signature;
    } else {
      s.plot.setData(aligned, true);
      if (newRun && span) s.plot.setScale("x", { min: span[0], max: span[1] });
    }
    s.box.dataset.envelope = envelope ? "1" : "";
    s.box.dataset.batch = String(data.batch || 1);
    s.box.dataset.points = String(data.time.length);
    if (final) s.box.dataset.final = "1"; else delete s.box.dataset.final;
  }
}

function metricSpan(signal, key, label, value, unit) {
  const v = numberOrNull(value);
  return el("span", { id: `metric-${signal}-${key}`, "data-value": v === null ? "" : String(v) },
    `${label} `, el("b", { text: v === null ? "–" : `${fmt(v, 4)}${unit ? " " + unit : ""}` }));
}

function showMetrics(metrics) {
  for (const [signal, m] of Object.entries(metrics)) {
    let box = document.getElementById(`metrics-${signal}`);
    if (!box) {
      box = el("div", { class: "metrics", id: `metrics-${signal}` });
      $("scopes").append(el("div", { class: "scope" }, el("h4", { text: signal }), box));
    }
    box.textContent = "";
    box.append(metricSpan(signal, "overshoot", "overshoot", m.overshoot_percent, "%"),
      metricSpan(signal, "rise", "rise", m.rise_time, "s"),
      metricSpan(signal, "settling", "settling", m.settling_time, "s"),
      metricSpan(signal, "final", "final", m.final, ""));
    if (Array.isArray(m.members) && m.members.length > 1) {
      box.append(el("span", { class: "members", id: `metric-${signal}-members`, "data-value": JSON.stringify(m.members.map((x) => (x ? numberOrNull(x.overshoot_percent) : null))) },
        "overshoot by member: ", el("b", { text: m.members.map((x, i) => `#${i} ${x ? fmt(x.overshoot_percent, 4) + " %" : "–"}`).join(", ") })));
    }
  }
}

// ----------------------------------------------------------------------------- analysis: linearize
function allPorts() {
  const ins = [], outs = [];
  for (const b of (state.diagram && state.diagram.blocks) || []) {
    for (const p of b.inputs || []) ins.push(`${b.name}.${p.name}`);
    for (const p of b.outputs || []) outs.push(`${b.name}.${p.name}`);
  }
  return { ins, outs };
}

function fillAnalysisSelects() {
  const { ins, outs } = allPorts();
  const blocks = state.diagram.blocks;
  const fill = (sel, groups, wanted) => {
    const keep = sel.value;
    sel.textContent = "";
    for (const [label, list] of groups) {
      if (!list.length) continue;
      const g = el("optgroup", { label });
      for (const p of list) g.append(el("option", { value: p, text: p }));
      sel.append(g);
    }
    const all = groups.flatMap(([, l]) => l);
    sel.value = all.includes(keep) ? keep : (all.includes(wanted) ? wanted : all[0] || "");
  };
  const ctrl = blocks.find((b) => /^control\./.test(b.type) && (b.outputs || []).length);
  const plants = blocks.filter((b) => (b.outputs || []).length && !/^(sink|source)\./.test(b.type));
  const plant = plants[plants.length - 1];
  fill($("lin-input"), [["outputs", outs], ["inputs", ins]], ctrl ? `${ctrl.name}.${ctrl.outputs[0].name}` : null);
  fill($("lin-output"), [["outputs", outs], ["inputs", ins]], plant ? `${plant.name}.${plant.outputs[0].name}` : null);
  const pid = blocks.filter((b) => b.type === "control.pid" || (b.params || []).some((p) => p.name === "kp"));
  const ds = $("ds-block");
  ds.textContent = "";
  for (const b of pid.length ? pid : blocks) ds.append(el("option", { value: b.name, text: b.name }));
  const fb = $("fmu-block");
  fb.textContent = "";
  fb.append(el("option", { value: "", text: "(whole diagram)" }));
  for (const b of blocks) fb.append(el("option", { value: b.name, text: `${b.name} (${b.type})` }));
}

function linePlot(name, holder, xs, ys, opts = {}) {
  if (state.plots[name]) state.plots[name].destroy();
  holder.textContent = "";
  const width = opts.width || Math.max(300, Math.min(holder.parentElement.clientWidth / (opts.share || 1) - 16, 640));
  const series = [{ label: opts.xlabel || "x", value: (u, v) => fmt(v, 5) }];
  ys.forEach((y, i) => series.push({ label: (opts.labels || [])[i] || opts.ylabel || "y", stroke: (opts.colors || PALETTE)[i],
    width: 1.6, value: (u, v) => fmt(v, 5), spanGaps: true }));
  state.plots[name] = new uPlot({
    title: opts.title, width, height: opts.height || 220,
    scales: { x: { time: false, distr: opts.logx ? 3 : 1 }, y: { distr: opts.logy ? 3 : 1 } },
    cursor: { drag: { x: true, y: false } },
    series,
    axes: [{ label: opts.xlabel, size: 40 }, { label: opts.ylabel, size: 60 }],
  }, [xs, ...ys], holder);
  return state.plots[name];
}

$("linearize").addEventListener("click", guard(async () => {
  const r = await api("/api/linearize", {
    path: state.path, overrides: { ...overrides() }, input: $("lin-input").value, output: $("lin-output").value,
  });
  const poly = (c) => c.map((x) => fmt(x, 5)).join(", ");
  $("lin-result").textContent = `${r.input || $("lin-input").value} → ${r.output || $("lin-output").value}:  num [${poly(r.num)}]  den [${poly(r.den)}]`
    + `\npoles: ${(r.poles || []).map((p) => complexText(p)).join(", ") || "none"}`
    + `\nzeros: ${(r.zeros || []).map((p) => complexText(p)).join(", ") || "none"}`
    + (r.dcgain !== undefined ? `\nDC gain: ${fmt(r.dcgain, 5)}` : "");
  $("lin-result").style.whiteSpace = "pre-wrap";
  linePlot("bodeMag", $("bode-mag"), r.bode.w, [r.bode.mag_db], { title: "Bode magnitude", xlabel: "ω (rad/s)", ylabel: "dB", logx: true, share: 3 });
  linePlot("bodePhase", $("bode-phase"), r.bode.w, [r.bode.phase_deg], { title: "Bode phase", xlabel: "ω (rad/s)", ylabel: "deg", logx: true, share: 3, colors: ["#d62728"] });
  linePlot("linStep", $("lin-step"), r.step.t, [r.step.y], { title: "Step response", xlabel: "t (s)", ylabel: "y", share: 3, colors: ["#2ca02c"] });
}));

// ----------------------------------------------------------------------------- analysis: root locus
const EXAMPLES = {
  knee: { plant: "3.492/s^2", controller: "(z-0.6475)/z", dt: "1/69.9", hold: "foh" },
  cont: { plant: "1/(s*(s+2))", controller: "", dt: "", hold: "zoh" },
  lead: { plant: "1/(s*(s+1)*(s+5))", controller: "(s+1.5)/(s+10)", dt: "", hold: "zoh" },
};
$("rl-examples").addEventListener("change", () => {
  const ex = EXAMPLES[$("rl-examples").value];
  if (!ex) return;
  $("rl-plant").value = ex.plant; $("rl-controller").value = ex.controller; $("rl-dt").value = ex.dt; $("rl-hold").value = ex.hold;
  $("rl-examples").value = "";
});

$("rl-draw").addEventListener("click", guard(() => drawRlocus({
  plant: optionalText("rl-plant"), controller: optionalText("rl-controller"), dt: optionalText("rl-dt"), hold: $("rl-hold").value,
})));
$("lin-rlocus").addEventListener("click", guard(() => drawRlocus({
  plant: null, path: state.path, overrides: { ...overrides() }, input: $("lin-input").value, output: $("lin-output").value,
  controller: null, dt: null, hold: $("rl-hold").value,
})));

async function drawRlocus(body) {
  const r = await api("/api/rlocus", body);
  state.rl = r;
  state.rlPoint = null;
  state.rlView = locusView(r);
  const canvas = $("rlocus-canvas");
  canvas.dataset.session = r.session;
  canvas.dataset.dt = r.dt === null || r.dt === undefined ? "" : String(r.dt);
  $("rl-open-loop").textContent = (r.open_loop ? `L = ${r.open_loop}` : "") + (r.dt ? `   (T = ${fmt(r.dt, 5)} s)` : "  (continuous)");
  for (const id of ["rlocus-gain", "rlocus-poles", "rlocus-overshoot", "rlocus-rise", "rlocus-settling"]) {
    $(id).textContent = "–"; delete $(id).dataset.value;
  }
  drawLocus();
}

// the plotted window: square around the open-loop poles and zeros (and the unit circle; in
// the z-plane what lies far outside it is left out of the first view: wheel to zoom out)
function locusView(r) {
  let pts = [...(r.open_poles || []), ...(r.open_zeros || [])];
  if (r.dt) pts = pts.filter(([re, im]) => Math.hypot(re, im) <= 1.6).concat([[1, 0], [-1, 0], [0, 1], [0, -1]]);
  if (!pts.length) pts.push([0, 0]);
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => Math.abs(p[1]));
  const x0 = Math.min(...xs), x1 = Math.max(...xs);
  const half = 0.6 * Math.max(x1 - x0, 2 * Math.max(...ys), r.dt ? 2 : 1);
  return { cx: 0.5 * (x0 + x1), cy: 0, half };
}

function locusTransform(canvas) {
  const v = state.rlView;
  const W = canvas.width, H = canvas.height, pad = 30;
  const scale = Math.min((W - 2 * pad) / (2 * v.half), (H - 2 * pad) / (2 * v.half));
  return {
    scale,
    toPx: (re, im) => [W / 2 + (re - v.cx) * scale, H / 2 - (im - v.cy) * scale],
    toPlane: (px, py) => [v.cx + (px - W / 2) / scale, v.cy - (py - H / 2) / scale],
  };
}

function niceStep(span) {
  const raw = span / 8, p = Math.pow(10, Math.floor(Math.log10(raw)));
  return [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw);
}

function drawLocus() {
  const r = state.rl;
  const canvas = $("rlocus-canvas");
  if (!r || !canvas.offsetParent) return;
  const ctx = canvas.getContext("2d");
  const T = locusTransform(canvas);
  const W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
  // grid and axes
  const [re0, im1] = T.toPlane(0, 0), [re1, im0] = T.toPlane(W, H);
  const step = niceStep(re1 - re0);
  ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = "#67737f"; ctx.lineWidth = 1;
  for (let x = Math.ceil(re0 / step) * step; x <= re1; x += step) {
    const [px] = T.toPx(x, 0);
    ctx.strokeStyle = Math.abs(x) < step / 2 ? "#8795a1" : "#eef1f4";
    ctx.beginPath(); ctx.moveTo(px, 0); ctx.lineTo(px, H); ctx.stroke();
    ctx.fillText(fmt(Number(x.toPrecision(6)), 3), px + 2, H - 4);
  }
  for (let y = Math.ceil(im0 / step) * step; y <= im1; y += step) {
    const [, py] = T.toPx(0, y);
    ctx.strokeStyle = Math.abs(y) < step / 2 ? "#8795a1" : "#eef1f4";
    ctx.beginPath(); ctx.moveTo(0, py); ctx.lineTo(W, py); ctx.stroke();
    if (Math.abs(y) >= step / 2) ctx.fillText(fmt(Number(y.toPrecision(6)), 3) + "j", 3, py - 2);
  }
  ctx.fillStyle = "#1d2630";
  ctx.fillText("Re", W - 20, T.toPx(0, 0)[1] - 4);
  ctx.fillText("Im", T.toPx(0, 0)[0] + 4, 12);
  if (r.dt) {  // unit circle
    const [cx, cy] = T.toPx(0, 0);
    ctx.setLineDash([5, 4]); ctx.strokeStyle = "#67737f";
    ctx.beginPath(); ctx.arc(cx, cy, T.scale, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
  }
  // branches
  ctx.lineWidth = 1.8;
  r.branches.forEach((branch, j) => {
    ctx.strokeStyle = PALETTE[j % PALETTE.length];
    ctx.beginPath();
    branch.forEach(([re, im], i) => {
      const [px, py] = T.toPx(re, im);
      if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
    });
    ctx.stroke();
  });
  // open-loop poles (x) and zeros (o)
  ctx.strokeStyle = "#111"; ctx.lineWidth = 2;
  for (const [re, im] of r.open_poles || []) {
    const [px, py] = T.toPx(re, im);
    ctx.beginPath(); ctx.moveTo(px - 6, py - 6); ctx.lineTo(px + 6, py + 6); ctx.moveTo(px + 6, py - 6); ctx.lineTo(px - 6, py + 6); ctx.stroke();
  }
  for (const [re, im] of r.open_zeros || []) {
    const [px, py] = T.toPx(re, im);
    ctx.beginPath(); ctx.arc(px, py, 6, 0, 2 * Math.PI); ctx.stroke();
  }
  // closed-loop poles at the chosen gain
  if (state.rlPoint) {
    ctx.fillStyle = "#c62828"; ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5;
    for (const [re, im] of state.rlPoint.poles) {
      const [px, py] = T.toPx(re, im);
      ctx.beginPath(); ctx.rect(px - 5, py - 5, 10, 10); ctx.fill(); ctx.stroke();
    }
  }
  // legend
  ctx.fillStyle = "rgba(255,255,255,.85)"; ctx.fillRect(W - 150, 6, 144, 50);
  ctx.fillStyle = "#1d2630"; ctx.font = "11px system-ui, sans-serif";
  ctx.fillText("×  open-loop poles", W - 142, 20);
  ctx.fillText("○  open-loop zeros", W - 142, 34);
  ctx.fillStyle = "#c62828"; ctx.fillText("■", W - 142, 48); ctx.fillStyle = "#1d2630"; ctx.fillText("   closed loop at k", W - 142, 48);
}

// dragging: one /api/rlocus/point request in flight, the latest point waits for it
const rlQueue = { busy: false, next: null };
async function sendPoint(body) {
  if (!state.rl) return;
  if (rlQueue.busy) { rlQueue.next = body; return; }
  rlQueue.busy = true;
  document.body.dataset.rlocusBusy = "1";
  try {
    const r = await api("/api/rlocus/point", { session: state.rl.session, ...body });
    showPoint(r, body);
  } catch (err) { showError(err); } finally {
    rlQueue.busy = false;
    if (rlQueue.next) { const b = rlQueue.next; rlQueue.next = null; sendPoint(b); } else document.body.dataset.rlocusBusy = "0";
  }
}

function showPoint(r, body) {
  state.rlPoint = r;
  const g = $("rlocus-gain");
  g.textContent = fmt(r.gain, 7);
  g.dataset.value = String(r.gain);
  g.dataset.request = JSON.stringify(body);
  const poles = $("rlocus-poles");
  poles.textContent = r.poles.map((p) => complexText(p, 6)).join(",  ");
  poles.dataset.value = JSON.stringify(r.poles);
  if (document.activeElement !== $("rlocus-gain-input")) $("rlocus-gain-input").value = fmt(r.gain, 7);
  const m = r.metrics || {};
  for (const [id, v, unit] of [["rlocus-overshoot", m.overshoot_percent, "%"], ["rlocus-rise", m.rise_time, "s"], ["rlocus-settling", m.settling_time, "s"]]) {
    const n = numberOrNull(v);
    $(id).textContent = n === null ? (r.stable === false ? "unstable" : "–") : `${fmt(n, 4)} ${unit}`;
    $(id).dataset.value = n === null ? "" : String(n);
  }
  drawLocus();
  const holder = $("rl-step");
  if (r.step && r.step.t && r.step.t.length) {
    linePlot("rlStep", holder, r.step.t, [r.step.y], { title: `closed-loop step, k = ${fmt(r.gain, 5)}`, xlabel: "t (s)", ylabel: "y", width: 420, height: 200, colors: ["#c62828"] });
  } else {
    if (state.plots.rlStep) { state.plots.rlStep.destroy(); delete state.plots.rlStep; }
    holder.textContent = r.stable === false ? "unstable closed loop: no step" : "";
  }
  document.body.dataset.rlocusAt = String(performance.now());
}

const canvas = $("rlocus-canvas");
let dragging = false;
function planePoint(ev) {
  const rect = canvas.getBoundingClientRect();
  const px = (ev.clientX - rect.left) * canvas.width / rect.width;
  const py = (ev.clientY - rect.top) * canvas.height / rect.height;
  return locusTransform(canvas).toPlane(px, py);
}
canvas.addEventListener("mousedown", (ev) => {
  if (!state.rl) return;
  dragging = true;
  ev.preventDefault();
  sendPoint({ point: planePoint(ev) });
});
window.addEventListener("mousemove", (ev) => { if (dragging && state.rl) sendPoint({ point: planePoint(ev) }); });
window.addEventListener("mouseup", () => { dragging = false; });
canvas.addEventListener("wheel", (ev) => {  // zoom about the pointer
  if (!state.rl) return;
  ev.preventDefault();
  const [re, im] = planePoint(ev);
  const f = Math.exp(Math.sign(ev.deltaY) * 0.15);
  const v = state.rlView;
  state.rlView = { cx: re + (v.cx - re) * f, cy: im + (v.cy - im) * f, half: v.half * f };
  drawLocus();
}, { passive: false });
canvas.addEventListener("dblclick", () => { if (state.rl) { state.rlView = locusView(state.rl); drawLocus(); } });
const gainInput = $("rlocus-gain-input");
const sendGain = () => {
  const k = Number(gainInput.value);
  if (gainInput.value.trim() === "" || !Number.isFinite(k)) { gainInput.classList.add("invalid"); return; }
  gainInput.classList.remove("invalid");
  sendPoint({ gain: k });
};
gainInput.addEventListener("change", sendGain);
gainInput.addEventListener("keydown", (ev) => { if (ev.key === "Enter") sendGain(); });

// ----------------------------------------------------------------------------- analysis: design
$("ds-run").addEventListener("click", guard(async () => {
  const r = await api("/api/design", {
    plant: optionalText("rl-plant"), controller_kind: $("ds-kind").value, overshoot: Number($("ds-overshoot").value),
    rise_time: Number($("ds-rise").value), dt: optionalText("rl-dt"), hold: $("rl-hold").value,
  });
  state.design = r;
  $("ds-title").textContent = r.title || "";
  const body = $("ds-table").tBodies[0];
  body.textContent = "";
  const rows = Array.isArray(r.rows) ? r.rows : Object.entries(r).filter(([, v]) => typeof v !== "object");
  for (const [k, v] of rows) body.append(el("tr", {}, el("td", { text: k }), el("td", { class: "mono", text: textOf(v) })));
  $("ds-note").textContent = r.note || "";
  $("ds-apply").disabled = !(r.gains && Object.keys(r.gains).length);
  if (r.step && r.step.t) linePlot("dsStep", $("ds-step"), r.step.t, [r.step.y], { title: "designed closed-loop step", xlabel: "t (s)", ylabel: "y", width: 520 });
}));

$("ds-apply").addEventListener("click", guard(async () => {
  const g = state.design && state.design.gains;
  if (!g || !state.path) return;
  const block = $("ds-block").value;
  const gains = {};
  for (const k of ["kp", "ki", "kd"]) if (typeof g[k] === "number") gains[`${block}.${k}`] = g[k];
  const body = { path: state.path, gains, confirm: false };
  const preview = await api("/api/apply-gains", body);
  showDiff(`Apply gains to ${state.path}`, preview.diff, async () => {
    await api("/api/apply-gains", { ...body, confirm: true });
    await openDiagram(state.path, false);
  });
}));

// ----------------------------------------------------------------------------- actions
function fileResult(box, file, extra) {
  box.textContent = "";
  const abs = state.folder ? `${state.folder.replace(/\/$/, "")}/${file}` : file;
  box.append("written: ", el("a", { href: "file://" + abs, text: file, title: abs, target: "_blank", "data-file": file }));
  if (extra) box.append(el("div", { class: "muted", text: extra }));
}

$("fmu-export").addEventListener("click", guard(async () => {
  $("fmu-result").textContent = "exporting…";
  try {
    const r = await api("/api/export-fmu", { path: state.path, block: $("fmu-block").value || null, backend: $("fmu-backend").value });
    fileResult($("fmu-result"), r.file, r.problems && r.problems.length ? `validation: ${r.problems.join("; ")}` : null);
  } catch (err) { $("fmu-result").textContent = ""; throw err; }
}));

$("report-write").addEventListener("click", guard(async () => {
  $("report-result").textContent = "writing…";
  try {
    const r = await api("/api/report", { path: state.path, overrides: { ...overrides() } });
    fileResult($("report-result"), r.file);
  } catch (err) { $("report-result").textContent = ""; throw err; }
}));

let tune = null;
$("tune-start").addEventListener("click", guard(async () => {
  let r;
  try {
    r = await api("/api/tune", { path: state.path, spec: $("tune-spec").value.trim() });
  } catch (err) {
    if (err.status === 404 || err.status === 405) { $("tune-status").textContent = "this server offers no tuning"; return; }
    throw err;
  }
  tune = { id: r.run, it: [], best: [], mean: [] };
  $("tune-status").textContent = "tuning…";
  $("tune-stop").disabled = false;
  const es = new EventSource(withToken(`/api/run/${encodeURIComponent(r.run)}/events`));
  tune.es = es;
  es.addEventListener("progress", (ev) => { $("tune-status").textContent = `tuning… ${Math.round(JSON.parse(ev.data).fraction * 100)} %`; });
  es.addEventListener("convergence", (ev) => {
    const c = JSON.parse(ev.data);
    tune.it.push(c.iteration); tune.best.push(c.best); tune.mean.push(c.mean);
    const holder = $("tune-plot");
    if (tune.it.length === 1) {
      tune.logy = c.best > 0 && c.mean > 0;  // costs span decades: log axis when it can
      linePlot("tune", holder, tune.it, [tune.best, tune.mean], { title: "convergence", xlabel: "iteration", ylabel: tune.logy ? "cost (log)" : "cost", labels: ["best", "mean"], width: 640, logy: tune.logy });
    } else {
      const pos = (list) => (tune.logy ? list.map((v) => (v > 0 ? v : null)) : list);
      state.plots.tune.setData([tune.it, pos(tune.best), pos(tune.mean)]);
    }
  });
  es.addEventListener("done", (ev) => {
    es.close();
    const d = JSON.parse(ev.data);
    const m = d.meta || {};
    const best = m.best && typeof m.best === "object" ? Object.entries(m.best).map(([k, v]) => `${k} = ${fmt(v, 5)}`).join(", ") : "";
    $("tune-status").textContent = d.status + (d.reason ? `: ${d.reason}` : "")
      + (m.best_cost !== undefined ? ` · best cost ${fmt(m.best_cost, 4)}` : "") + (best ? ` · ${best}` : "");
    $("tune-stop").disabled = true;
  });
}));
$("tune-stop").addEventListener("click", guard(async () => { if (tune) await api(`/api/run/${encodeURIComponent(tune.id)}/stop`, {}); }));

// a small hook for tests and benchmarks: where a plane point of the locus is on the screen
window.simwireWorkbench = {
  state,
  locusClientPoint(re, im) {
    const rect = canvas.getBoundingClientRect();
    const [px, py] = locusTransform(canvas).toPx(re, im);
    return [rect.left + px * rect.width / canvas.width, rect.top + py * rect.height / canvas.height];
  },
};

// ----------------------------------------------------------------------------- start
// readyAt: ms from the navigation to the diagram list and the first diagram shown
guard(loadDiagrams)().then(() => {
  document.body.dataset.readyAt = String(performance.now());
  document.body.dataset.ready = "1";
});
