// The metrofarm dashboard: plain JavaScript over the coordinator's JSON API
// (docs/http.md). Pages: #/ (jobs), #/job/ID, #/workers. Live data comes
// from the job's event stream, or from polling every 1.5 s when a token is
// needed (an EventSource cannot send the bearer header) or when the page's
// address asks for it with ?poll (a headless browser's virtual time does
// not advance while a stream is open).
"use strict";

const POLL_MS = 1500;
const FORCE_POLL = new URLSearchParams(location.search).has("poll");
let timer = null, source = null, page = 0, selRegion = 5;

function token() { return sessionStorage.getItem("metrofarm-token") || ""; }

function headers() {
  const t = token();
  return t ? { Authorization: "Bearer " + t } : {};
}

async function api(path, opts) {
  const r = await fetch(path, Object.assign({ headers: headers(), cache: "no-store" }, opts || {}));
  if (r.status === 401) { askToken(); throw new Error("the token was refused"); }
  if (!r.ok) {
    let why = r.statusText;
    try { why = (await r.json()).error; } catch (e) { /* not JSON */ }
    throw new Error(why);
  }
  return r;
}

function askToken() {
  const f = document.getElementById("login");
  f.hidden = false;
  f.onsubmit = (ev) => {
    ev.preventDefault();
    sessionStorage.setItem("metrofarm-token", document.getElementById("token").value.trim());
    f.hidden = true;
    route();
  };
}

function el(tag, attrs, ...kids) {
  const ns = ["svg", "line", "polyline", "rect", "text", "circle", "g", "path"].includes(tag);
  const e = ns ? document.createElementNS("http://www.w3.org/2000/svg", tag)
               : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null) continue;
    if (k === "text") e.textContent = v;
    else if (k === "onclick") e.addEventListener("click", v);
    else e.setAttribute(k, v);
  }
  for (const k of kids) if (k !== null && k !== undefined) e.append(k);
  return e;
}

function fmt(v, digits) {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  if (typeof v !== "number") return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return v.toExponential(digits || 2);
  return v.toPrecision(digits || 3).replace(/\.?0+$/, (m) => (m.startsWith(".") ? "" : m));
}

function seconds(s) {
  if (s === null || s === undefined || s < 0) return "–";
  if (s < 90) return s.toFixed(0) + " s";
  if (s < 5400) return (s / 60).toFixed(1) + " min";
  return (s / 3600).toFixed(1) + " h";
}

function bar(p, title) {
  const inner = el("div");
  inner.style.width = Math.round(100 * Math.min(1, Math.max(0, p || 0))) + "%";
  return el("div", { class: "bar", title }, inner);
}

function setStatus(text) { document.getElementById("status").textContent = text; }

function stop() {
  if (timer) clearTimeout(timer);
  if (source) source.close();
  timer = null; source = null; page++;
}

function every(fn) {
  const mine = page;
  const tick = async () => {
    try { await fn(); setStatus("updated " + new Date().toLocaleTimeString()); }
    catch (e) { setStatus(e.message); }
    if (mine === page) timer = setTimeout(tick, POLL_MS);
  };
  tick();
}

// Jobs list.
function jobsPage(main) {
  const body = el("tbody");
  main.replaceChildren(el("h1", { text: "Jobs" }), el("table", { id: "jobs" },
    el("thead", {}, el("tr", {},
      el("th", { text: "job", title: "The job's id; click it for its page" }),
      el("th", { text: "scene" }),
      el("th", { text: "state", title: "queued, pool (seed pool being built), running, done, failed or cancelled" }),
      el("th", { text: "progress", title: "The largest share used of the job's budgets: time, mutations, or error target" }),
      el("th", { text: "est. rel. error", title: "Estimated relative error of the merged image: sqrt(estimated relMSE), from how much the chain groups disagree, with the separate pass's variance and the seed pool's b* errors per pixel" }),
      el("th", { text: "mutations", title: "Mutations (Metropolis steps) made by all chains so far" }),
      el("th", { text: "time left", title: "The time budget's rest, or the progress so far extrapolated" }))),
    body));
  every(async () => {
    const d = await (await api("/api/v1/jobs")).json();
    body.replaceChildren(...d.jobs.slice().reverse().map((j) => el("tr", { class: "job-row" },
      el("td", {}, el("a", { href: "#/job/" + j.id, text: j.id })),
      el("td", { text: j.name }),
      el("td", { class: "state-" + j.state, text: j.state, title: j.message }),
      el("td", {}, bar(j.progress, (100 * j.progress).toFixed(1) + " %")),
      el("td", { text: fmt(j.rel_error) }),
      el("td", { text: fmt(j.mutations) }),
      el("td", { text: seconds(j.time_left) }))));
  });
}

// Workers.
function workersPage(main) {
  const body = el("tbody");
  main.replaceChildren(el("h1", { text: "Workers" }), el("table", {},
    el("thead", {}, el("tr", {}, el("th", { text: "name" }), el("th", { text: "address" }),
      el("th", { text: "cores", title: "Cores the worker announced (Hello.cores)" }),
      el("th", { text: "leases", title: "Slices of chain groups it holds now" }),
      el("th", { text: "mutations/s", title: "Its mutations per second, smoothed over the last seconds" }),
      el("th", { text: "connected", title: "Time since it joined" }),
      el("th", { text: "build" }))), body));
  every(async () => {
    const d = await (await api("/api/v1/workers")).json();
    body.replaceChildren(...d.workers.map((w) => el("tr", {}, el("td", { text: w.name }),
      el("td", { text: w.address }), el("td", { text: w.cores }), el("td", { text: w.leases }),
      el("td", { text: fmt(w.mutations_per_second) }), el("td", { text: seconds(w.connected_seconds) }),
      el("td", { text: w.build }))));
  });
}

// The error-against-time curve, log scale.
function curve(trace) {
  const W = 480, H = 220, L = 52, B = 28;
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, id: "curve" });
  const pts = trace.filter((t) => t[2] > 0);
  if (pts.length < 1) { svg.append(el("text", { x: 10, y: 20, text: "no estimate yet" })); return svg; }
  const tmax = Math.max(...pts.map((t) => t[0])) || 1;
  const vals = pts.map((t) => t[2]).concat(pts.filter((t) => t[5] > 0).map((t) => t[5]));
  let lo = Math.floor(Math.log10(Math.min(...vals))), hi = Math.ceil(Math.log10(Math.max(...vals)));
  if (hi === lo) hi++;
  const x = (t) => L + (W - L - 10) * t / tmax;
  const y = (v) => 10 + (H - B - 10) * (hi - Math.log10(v)) / (hi - lo);
  for (let e = lo; e <= hi; e++) {
    svg.append(el("line", { x1: L, x2: W - 10, y1: y(10 ** e), y2: y(10 ** e), stroke: "#e3e6ea" }),
      el("text", { x: 4, y: y(10 ** e) + 4, "font-size": 11, fill: "#66707a", text: "1e" + e }));
  }
  svg.append(el("text", { x: W - 60, y: H - 6, "font-size": 11, fill: "#66707a", text: seconds(tmax) }),
    el("polyline", { fill: "none", stroke: "#2a6fb0", "stroke-width": 2,
      points: pts.map((t) => x(t[0]) + "," + y(t[2])).join(" ") },
      el("title", {}, "estimated relMSE (from the groups' disagreement)")));
  const truth = pts.filter((t) => t[5] > 0);
  if (truth.length) svg.append(el("polyline", { fill: "none", stroke: "#c0392b", "stroke-width": 2,
    points: truth.map((t) => x(t[0]) + "," + y(t[5])).join(" ") }, el("title", {}, "true relMSE against the reference")));
  return svg;
}

function zColour(z) {
  if (z === null || Number.isNaN(z)) return "#eee";
  const a = Math.min(1, Math.abs(z) / 3);
  return z > 0 ? `rgba(192,57,43,${a})` : `rgba(42,111,176,${a})`;
}

// Per-group estimates over the image's regions, with z against the merge.
function regionTable(rg) {
  if (!rg) return el("p", { class: "muted", text: "no region estimates yet" });
  const n = rg.nx * rg.ny;
  const head = el("tr", {}, el("th", { text: "group", title: "Chain group (chain k belongs to group k mod G)" }));
  for (let r = 0; r < n; r++) {
    head.append(el("th", { class: r === selRegion ? "sel" : null, text: "r" + r,
      title: `Region ${r}: column ${r % rg.nx}, row ${Math.floor(r / rg.nx)} of a ${rg.nx}×${rg.ny} grid; click for its error bars`,
      onclick: () => { selRegion = r; } }));
  }
  const merged = el("tr", {}, el("td", { text: "merge", title: "The merged estimate of each region's mean luminance ± its standard error between groups" }));
  for (let r = 0; r < n; r++) {
    merged.append(el("td", { text: fmt(rg.merged[r]), title: `merge ${fmt(rg.merged[r], 4)} ± ${fmt(rg.se[r], 2)} (standard error between groups)` }));
  }
  const rows = rg.groups.map((g) => {
    const tr = el("tr", { class: "group-row" }, el("td", { text: "g" + g.group, title: `${fmt(g.mutations)} mutations` }));
    for (let r = 0; r < n; r++) {
      const td = el("td", { class: "z" + (r === selRegion ? " sel" : ""), text: fmt(g.z[r], 2),
        title: `group ${g.group}, region ${r}: mean ${fmt(g.mean[r], 4)}; ${fmt(g.z[r], 2)} σ from the merge (σ: one group's spread in this region). Groups that mix stay within about ±2 σ.` });
      td.style.background = zColour(g.z[r]);
      tr.append(td);
    }
    return tr;
  });
  return el("table", { class: "regions", id: "regions" }, el("thead", {}, head), el("tbody", {}, merged, ...rows));
}

// The selected region's group means with ±σ bars, side by side.
function errorBars(rg) {
  const W = 480, H = 180;
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}` });
  if (!rg) return svg;
  const r = selRegion, m = rg.merged[r], sd = rg.se[r] * Math.sqrt(rg.groups.length);
  const vals = rg.groups.map((g) => g.mean[r]).filter((v) => v !== null);
  if (!vals.length || !(sd > 0)) return svg;
  const lo = Math.min(...vals, m) - 1.2 * sd, hi = Math.max(...vals, m) + 1.2 * sd;
  const y = (v) => 10 + (H - 30) * (hi - v) / (hi - lo);
  const step = (W - 40) / rg.groups.length;
  svg.append(el("line", { x1: 30, x2: W - 10, y1: y(m), y2: y(m), stroke: "#2e8b57" }, el("title", {}, `merge ${fmt(m, 4)}`)));
  rg.groups.forEach((g, i) => {
    const v = g.mean[r];
    if (v === null) return;
    const cx = 35 + step * (i + 0.5);
    svg.append(el("line", { x1: cx, x2: cx, y1: y(v - sd), y2: y(v + sd), stroke: "#66707a" }),
      el("circle", { cx, cy: y(v), r: 3.5, fill: "#2a6fb0" },
        el("title", {}, `group ${g.group}: ${fmt(v, 4)} ± ${fmt(sd, 2)} (${fmt(g.z[r], 2)} σ)`)));
  });
  svg.append(el("text", { x: 30, y: H - 6, "font-size": 11, fill: "#66707a",
    text: `region r${r}: each group's mean ± one group's σ; the line is the merge` }));
  return svg;
}

// R-hat or ESS over the tiles, flagged tiles outlined.
function heat(tiles, key, lo, hi, label, invert) {
  if (!tiles) return el("p", { class: "muted", text: "needs 4 statistics batches" });
  const g = el("div", { class: "heat", id: "heat-" + key });
  g.style.gridTemplateColumns = `repeat(${tiles.tiles_x}, 1fr)`;
  const flagged = new Set(tiles.flagged);
  tiles[key].forEach((v, t) => {
    const f = Math.min(1, Math.max(0, ((v === null ? hi : v) - lo) / (hi - lo)));
    const s = invert ? 1 - f : f;
    const d = el("div", { class: flagged.has(t) ? "flag" : null,
      title: `tile ${t} (${t % tiles.tiles_x}, ${Math.floor(t / tiles.tiles_x)}): ${label} ${fmt(v, 4)}${flagged.has(t) ? " — flagged: its groups do not mix yet" : ""}` });
    d.style.background = `hsl(${120 - 120 * s}, 70%, ${85 - 35 * s}%)`;
    g.append(d);
  });
  return g;
}

function stat(dl, name, value, title) {
  dl.append(el("dt", { text: name, title }),
    el("dd", { id: "stat-" + name.replace(/[^a-z]+/gi, "-"), text: value, title }));
}

// What the image holds once decoded: its size and the share of pixels that
// are not black, kept on the element (data-lit) for a quick look, and for
// the end-to-end test.
function measureImage(img) {
  const c = document.createElement("canvas");
  c.width = img.naturalWidth;
  c.height = img.naturalHeight;
  if (!c.width || !c.height) return;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  const px = g.getImageData(0, 0, c.width, c.height).data;
  let lit = 0;
  for (let i = 0; i < px.length; i += 4) lit += px[i] + px[i + 1] + px[i + 2] > 24 ? 1 : 0;
  img.dataset.size = c.width + "x" + c.height;
  img.dataset.lit = (lit / (px.length / 4)).toFixed(3);
  img.title = `The merged image, tone-mapped (sRGB, exposure 0), ${img.dataset.size}, ` +
    `${(100 * img.dataset.lit).toFixed(0)} % of pixels lit; refreshed with the statistics`;
}

function jobView(j) {
  const dl = el("dl");
  stat(dl, "state", j.state + (j.message ? " — " + j.message : ""), "What the job is doing");
  stat(dl, "progress", (100 * j.progress).toFixed(1) + " %", "The largest share used of its budgets");
  stat(dl, "time left", seconds(j.time_left), "The time budget's rest, or the progress extrapolated");
  stat(dl, "b*", `${fmt(j.b, 5)} ± ${fmt(j.b_se, 2)}`, "The seed pool's estimate of the image's total brightness (the chains' normalization) and its standard error; se(b*)/b* is a scale error that chain agreement cannot see");
  stat(dl, "pool", `ESS ${fmt(j.pool.ess)}, largest share ${fmt(j.pool.max_share, 2)}, ${fmt(j.pool.samples)} samples`, "Pool health: effective sample size of its weights and the largest single weight's share");
  stat(dl, "est. relMSE", fmt(j.est_relmse), "Mean over pixels of SE²/(I²+0.01), SE the standard error between chain groups");
  stat(dl, "est. rel. error", fmt(j.rel_error), "sqrt(est. relMSE + (se(b*)/b*)²)");
  stat(dl, "max R̂", fmt(j.max_rhat, 4), "The largest rank-normalized split-R̂ over tiles; above 1.01 the chains have not mixed");
  stat(dl, "flagged tiles", fmt(j.flagged_tiles), "Tiles whose R̂ or ESS says their error bar cannot be trusted yet");
  stat(dl, "acceptance", `small ${fmt(j.acceptance.small)}, large ${fmt(j.acceptance.large)}`, "Share of proposed small and large steps accepted");
  stat(dl, "mutations", `${fmt(j.mutations)} (${fmt(j.mutations_per_second)}/s)`, "Mutations by all chains, and per second since the chains started");
  stat(dl, "leases", `${j.leases.issued} issued, ${j.leases.reissued} re-issued, ${j.leases.moved} moved, ${j.leases.split} split`, "Slices of chain groups handed to workers");
  stat(dl, "deltas", `${j.deltas.applied} applied, ${j.deltas.duplicate} duplicate, ${j.deltas.stale} stale, ${j.deltas.malformed} malformed`, "Film deltas and what the merge did with them");
  const workers = el("tbody", {}, ...j.workers.map((w) => el("tr", {}, el("td", { text: w.name }),
    el("td", { text: fmt(w.mutations_per_second), title: "mutations per second now" }),
    el("td", { text: w.leases, title: "leases of this job it holds" }),
    el("td", { text: fmt(w.mutations), title: "mutations it contributed" }))));
  return { dl, workers };
}

function jobPage(main, id) {
  const img = el("img", { id: "image", alt: "the job's image", title: "The merged image, tone-mapped (sRGB, exposure 0), refreshed with the statistics" });
  img.addEventListener("load", () => measureImage(img));
  const cancel = el("button", { id: "cancel", text: "cancel", title: "Stop the job now; its results so far are written" });
  const parts = { info: el("div"), curve: el("div"), regions: el("div"), bars: el("div"),
    rhat: el("div"), ess: el("div"), workers: el("div") };
  const card = (title, help, body, wide) => el("section", { class: "card" + (wide ? " wide" : "") },
    el("h2", { text: title, title: help }), body);
  main.replaceChildren(el("h1", { id: "title", text: "Job " + id }),
    el("div", { class: "actions" }, cancel, el("a", { href: "#", id: "png", text: "image.png", title: "Download the image as shown" })),
    el("div", { class: "grid" },
      card("image", "The merged image so far", img),
      card("numbers", "Hover a name for what it means", parts.info),
      card("error against time", "Blue: estimated relMSE; red: true relMSE when the job has a reference", parts.curve),
      card("groups by region", "Each chain group's estimate of each region's mean luminance, as its distance from the merge in units of one group's spread (σ). The whole image's mean is b* in every group by construction, so only regions can disagree. Red: above the merge, blue: below.", parts.regions, true),
      card("error bars of the selected region", "Click a region's column in the table above", parts.bars),
      card("R̂ over tiles", "Rank-normalized split-R̂ per tile: green 1.0, red ≥ 1.1; flagged tiles are outlined", parts.rhat),
      card("bulk ESS over tiles", "Bulk effective sample size per tile as a share of the draws: green high, red low; flagged tiles are outlined", parts.ess),
      card("workers", "Workers that rendered this job", parts.workers)));
  cancel.addEventListener("click", async () => {
    cancel.disabled = true;
    try { await api(`/api/v1/jobs/${id}/cancel`, { method: "POST" }); } catch (e) { setStatus(e.message); }
  });
  let lastTrace = -1, loading = false;
  const show = (j) => {
    document.getElementById("title").textContent = `${j.name} — ${j.id}`;
    cancel.disabled = ["done", "failed", "cancelled"].includes(j.state);
    const v = jobView(j);
    parts.info.replaceChildren(v.dl);
    parts.curve.replaceChildren(curve(j.trace));
    parts.regions.replaceChildren(regionTable(j.regions));
    parts.bars.replaceChildren(errorBars(j.regions));
    parts.rhat.replaceChildren(heat(j.tiles, "rhat", 1.0, 1.1, "R̂", false));
    if (j.tiles) {
      const share = Object.assign({}, j.tiles, { ess_share: j.tiles.ess_bulk.map((e) => e / j.tiles.draws) });
      parts.ess.replaceChildren(heat(share, "ess_share", 0, 1, "bulk ESS / draws", true));
    }
    parts.workers.replaceChildren(el("table", {}, el("thead", {}, el("tr", {}, el("th", { text: "worker" }),
      el("th", { text: "mutations/s" }), el("th", { text: "leases" }), el("th", { text: "mutations" }))), v.workers));
    if (j.trace.length !== lastTrace && !loading) {
      lastTrace = j.trace.length;
      loading = true;
      api(`/api/v1/jobs/${id}/image.png`).then((r) => r.blob()).then((b) => {
        const u = URL.createObjectURL(b);
        if (img.src) URL.revokeObjectURL(img.src);
        img.src = u;
        document.getElementById("png").href = u;
        document.getElementById("png").download = id + ".png";
      }).catch(() => {}).finally(() => { loading = false; });
    }
    setStatus("updated " + new Date().toLocaleTimeString());
  };
  if (!token() && !FORCE_POLL && window.EventSource) {
    const mine = page;
    source = new EventSource(`/api/v1/jobs/${id}/events`);
    source.onmessage = (ev) => { if (mine === page) show(JSON.parse(ev.data)); };
    source.onerror = () => {
      if (source) source.close();
      source = null;
      if (mine === page) every(async () => show(await (await api(`/api/v1/jobs/${id}`)).json()));
    };
  } else {
    every(async () => show(await (await api(`/api/v1/jobs/${id}`)).json()));
  }
}

function route() {
  stop();
  const main = document.getElementById("main");
  const h = location.hash.replace(/^#/, "");
  const m = h.match(/^\/job\/([A-Za-z0-9_-]+)$/);
  if (m) jobPage(main, m[1]);
  else if (h === "/workers") workersPage(main);
  else jobsPage(main);
}

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", route);
