// bt_ros web: the live view of running executors (and the replay of recordings).
// Plain JS, no build step, no library. Everything that comes from an executor (names,
// reasons, blackboard values, file names) is untrusted text: the DOM is built with
// createElement(NS) and textContent only, never innerHTML.
"use strict";

(function () {
  const SVG = "http://www.w3.org/2000/svg";
  const SYMBOLS = {
    sequence: "→", reactive_sequence: "→ reactive", sequence_with_memory: "→ memory",
    fallback: "?", reactive_fallback: "? reactive", parallel: "⇒",
  };
  const STATUSES = ["RUNNING", "SUCCESS", "FAILURE", "IDLE", "SKIPPED"];
  const CONTROLS = new Set(["sequence", "reactive_sequence", "sequence_with_memory", "fallback",
    "reactive_fallback", "parallel", "state_machine", "subtree"]);
  const MIN_W = 56, MAX_W = 230, NODE_H = 40, GAP_X = 12, GAP_Y = 46, REASON_H = 14;
  const LARGE = 300, MAX_VALUE = 300, MAX_BOARD = 200, MAX_UPDATES = 2000;

  const $ = (id) => document.getElementById(id);
  const state = {
    config: { mode: "live" },
    selected: null,         // executor shown
    fleet: [],
    doc: null,              // last snapshot shown
    signature: "",          // structure of the drawing
    items: new Map(),       // path -> {g, rect, reason, item}
    edges: new Map(),       // child path -> path element
    collapsed: new Set(),
    view: { x: 20, y: 20, k: 1 },
    source: null,
    matches: [], matchIndex: -1,
    diag: {},
    fittedFor: null,
    picked: null,           // path of the node whose details are shown
  };
  // For tests and benchmarks: when each snapshot reached the DOM (Date.now(), ms).
  const probe = window.btView = { updates: [], draws: 0, lastSignature: "" };

  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    if (attrs) for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  }
  function sv(tag, attrs, text) {
    const e = document.createElementNS(SVG, tag);
    if (attrs) for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
    if (text !== undefined) e.textContent = text;
    return e;
  }
  function clear(node) { while (node.firstChild) node.removeChild(node.firstChild); }
  function cut(text, n) { text = String(text); return text.length > n ? text.slice(0, n - 1) + "…" : text; }
  function str(v) { return typeof v === "string" ? v : (v === undefined || v === null ? "" : String(v)); }

  // -- labels (as bt_ros.display.label) -------------------------------------------------
  function isDefaultName(item) {
    const kind = str(item.kind), name = str(item.name);
    return name === kind || name.startsWith(kind + "_");
  }
  function labelLines(item) {
    const kind = str(item.kind);
    let head = SYMBOLS[kind] || kind;
    let details = str(item.details);
    if (kind === "parallel") { head = head + " " + details; details = ""; }
    const first = isDefaultName(item) ? head : (SYMBOLS[kind] ? head + " " + str(item.name) : str(item.name));
    let second = SYMBOLS[kind] || isDefaultName(item) ? details : (kind + (details ? ": " + details : ""));
    const extra = item.extra || {};
    if (extra.state !== undefined) second = "state: " + str(extra.state);
    return [first, second];
  }
  function category(item) {
    if (!item.children || !item.children.length) return "leaf";
    return CONTROLS.has(str(item.kind)) ? "control" : "decorator";
  }

  // -- structure -----------------------------------------------------------------------
  function walk(item, fn, depth, parent) {
    fn(item, depth || 0, parent || null);
    for (const c of item.children || []) walk(c, fn, (depth || 0) + 1, item);
  }
  function structureOf(doc) {
    const parts = [str(doc.node), str(doc.tree_file), str(doc.loaded_at)];
    if (doc.root) walk(doc.root, (it) => { parts.push(str(it.path) + "|" + str(it.kind) + "|" + str(it.name) + "|" + (it.children ? it.children.length : 0)); });
    return parts.join("\n");
  }
  function onPathSet(doc) {
    // The running leaves and every node above them (state paths like "robot[nominal]" included).
    const running = new Set((doc.running || []).map(str));
    const set = new Set();
    function mark(item) {
      let on = running.has(str(item.path));
      for (const c of item.children || []) on = mark(c) || on;
      if (on) set.add(item.path);
      return on;
    }
    if (doc.root) mark(doc.root);
    return set;
  }

  // -- layout: leaves left to right, each parent centred over its children ------------
  const measure = (() => {
    const ctx = document.createElement("canvas").getContext("2d");
    return (text, px) => { ctx.font = px + "px system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif"; return ctx.measureText(text).width; };
  })();
  function nodeWidth(item) {
    const [first, second] = labelLines(item);
    const kids = item.children && item.children.length ? 12 : 0;
    const w = Math.max(measure(cut(first, 32), 11), measure(cut(second, 36), 10)) + 16 + kids;
    return Math.min(MAX_W, Math.max(MIN_W, Math.ceil(w)));
  }
  function layout(root) {
    const pos = new Map();
    let cursor = 0;
    function shift(item, dx) {
      const p = pos.get(item.path);
      if (!p) return;
      p.x += dx;
      if (!state.collapsed.has(item.path)) for (const c of item.children || []) shift(c, dx);
    }
    function place(item, depth) {
      const kids = state.collapsed.has(item.path) ? [] : (item.children || []);
      const w = nodeWidth(item), start = cursor;
      let x;
      if (!kids.length) { x = cursor; cursor += w + GAP_X; }
      else {
        for (const c of kids) place(c, depth + 1);
        const a = pos.get(kids[0].path), b = pos.get(kids[kids.length - 1].path);
        x = (a.x + a.w / 2 + b.x + b.w / 2) / 2 - w / 2;
        if (x < start) {  // wider than its children: move them under it
          const dx = start - x;
          for (const c of kids) shift(c, dx);
          cursor += dx; x = start;
        }
        cursor = Math.max(cursor, x + w + GAP_X);
      }
      pos.set(item.path, { x: x, y: depth * (NODE_H + REASON_H + GAP_Y), w: w });
    }
    place(root, 0);
    return pos;
  }

  // -- drawing -------------------------------------------------------------------------
  function draw(doc) {
    const began = performance.now();
    try { drawNow(doc); } finally { probe.drawMs = performance.now() - began; }
  }
  function drawNow(doc) {
    const nodes = $("nodes"), edges = $("edges");
    clear(nodes); clear(edges);
    state.items.clear(); state.edges.clear();
    probe.draws += 1;
    if (!doc.root) { $("no-tree").hidden = false; $("node-count").textContent = ""; return; }
    $("no-tree").hidden = true;
    const pos = layout(doc.root);
    let count = 0;
    function visit(item, parent) {
      count += 1;
      const p = pos.get(item.path);
      if (!p) return;
      if (parent) {
        const q = pos.get(parent.path);
        const x1 = q.x + q.w / 2, y1 = q.y + NODE_H, x2 = p.x + p.w / 2, y2 = p.y, my = (y1 + y2) / 2;
        const e = sv("path", { class: "edge", d: `M${x1},${y1} C${x1},${my} ${x2},${my} ${x2},${y2}` });
        edges.appendChild(e);
        state.edges.set(item.path, e);
      }
      const cat = category(item);
      const g = sv("g", { class: "node kind-" + cat, transform: `translate(${p.x},${p.y})` });
      g.dataset.path = str(item.path);
      const title = sv("title", null, str(item.path) + " (" + str(item.kind) + ")");
      const rect = sv("rect", { class: "box", width: p.w, height: NODE_H, rx: cat === "leaf" ? 2 : (cat === "decorator" ? 12 : 6) });
      const [first, second] = labelLines(item);
      const t1 = sv("text", { class: "label", x: 8, y: 16 }, cut(first, 32));
      const t2 = sv("text", { class: "sub", x: 8, y: 31 }, cut(second, 36));
      const reason = sv("text", { class: "reason", x: 2, y: NODE_H + 12 });
      g.append(title, rect, t1, t2, reason);
      const hasKids = item.children && item.children.length;
      if (hasKids) {
        const toggle = sv("g", { class: "toggle", transform: `translate(${p.w - 10},${NODE_H})` });
        toggle.append(sv("circle", { r: 7 }), sv("text", { y: 4 }, state.collapsed.has(item.path) ? "+" : "−"));
        toggle.addEventListener("click", (ev) => { ev.stopPropagation(); toggleCollapse(item.path); });
        g.appendChild(toggle);
        if (state.collapsed.has(item.path)) g.classList.add("collapsed");
      }
      g.addEventListener("click", () => { state.picked = str(item.path); showSelected(state.doc); });
      nodes.appendChild(g);
      state.items.set(item.path, { g: g, rect: rect, reason: reason, label: t1, sub: t2, title: title, w: p.w });
      if (!state.collapsed.has(item.path)) for (const c of item.children || []) visit(c, item);
    }
    visit(doc.root, null);
    let total = 0; walk(doc.root, () => { total += 1; });
    $("node-count").textContent = total + " nodes" + (count < total ? ` (${total - count} collapsed)` : "");
    applySearch(false);
  }

  function paint(doc) {
    // Statuses, reasons and the running path on the existing drawing.
    const onPath = onPathSet(doc);
    walk(doc.root, (item) => {
      const entry = state.items.get(item.path);
      if (!entry) return;  // inside a collapsed subtree
      const status = str(item.status) || "IDLE";
      const g = entry.g;
      g.dataset.status = status;
      for (const s of STATUSES) g.classList.toggle("st-" + s, s === status);
      g.classList.toggle("onpath", onPath.has(item.path));
      const [first, second] = labelLines(item);  // details and a machine's state change as it runs
      const firstText = cut(first, 32), secondText = cut(second, 36);
      if (entry.label.textContent !== firstText) entry.label.textContent = firstText;
      if (entry.sub.textContent !== secondText) entry.sub.textContent = secondText;
      const full = status === "FAILURE" && item.reason ? str(item.reason) : "";
      const reason = full ? "✗ " + cut(full, Math.max(36, Math.floor(entry.w / 5.5))) : "";
      if (entry.reason.textContent !== reason) {
        entry.reason.textContent = reason;
        entry.title.textContent = str(item.path) + " (" + str(item.kind) + ")" + (full ? "\nfailed: " + cut(full, 2000) : "");
      }
      const edge = state.edges.get(item.path);
      if (edge) edge.classList.toggle("onpath", onPath.has(item.path));
    });
  }

  // A big tree opens showing its top levels (at most LARGE nodes) and the running path.
  function autoCollapse(doc) {
    state.collapsed.clear();
    if (!doc.root) return;
    const byDepth = [];
    walk(doc.root, (item, depth) => { (byDepth[depth] = byDepth[depth] || []).push(item); });
    let shown = 0, depth = 0;
    while (depth < byDepth.length && shown + byDepth[depth].length <= LARGE) { shown += byDepth[depth].length; depth += 1; }
    if (depth >= byDepth.length) return;  // small enough to show whole
    const onPath = onPathSet(doc);
    const last = Math.max(0, depth - 1);
    walk(doc.root, (item, d) => {
      if (d >= last && item.children && item.children.length && !onPath.has(item.path)) state.collapsed.add(item.path);
    });
  }

  function toggleCollapse(path) {
    if (state.collapsed.has(path)) state.collapsed.delete(path); else state.collapsed.add(path);
    if (state.doc) { draw(state.doc); paint(state.doc); }
  }

  // -- panels --------------------------------------------------------------------------
  function row(table, key, value, cls) {
    const tr = el("tr");
    tr.append(el("td", { class: "k" }, key), el("td", { class: "v" + (cls ? " " + cls : "") }, value));
    table.appendChild(tr);
  }
  function showInfo(doc) {
    const info = $("info");
    clear(info);
    const add = (text, cls) => { info.appendChild(el("span", cls ? { class: cls } : null, text)); info.appendChild(document.createTextNode("  ")); };
    add("tree: " + (str(doc.tree_file) || "(none)"));
    add("state: " + str(doc.state));
    if (doc.last_result) add("last run: " + str(doc.last_result), str(doc.last_result).startsWith("SUCCESS") ? "" : "failure");
    if (doc.refused) add("refused a new tree: " + cut(str(doc.refused), 300), "failure");
    if (doc.error) add("error: " + cut(str(doc.error), 300), "failure");
    if (doc.loading) add("loading " + str(doc.loading));
    if (doc.clock_wait) add(str(doc.clock_wait));
    if (doc.stopped_by) add("stopped " + str(doc.stopped_by));
    const badge = $("root-badge");
    badge.textContent = str(doc.status) || "no tree";
    badge.className = "badge " + (str(doc.status) || "");
  }
  function showSelected(doc) {
    // Everything the snapshot says about the clicked node, untruncated (as text).
    const t = $("selected");
    if (!state.picked || !doc || !doc.root) return;
    let found = null;
    walk(doc.root, (item) => { if (str(item.path) === state.picked) found = item; });
    clear(t);
    if (!found) { row(t, "", "(not in this tree)"); return; }
    row(t, "name", str(found.name));
    row(t, "path", str(found.path));
    row(t, "kind", str(found.kind));
    row(t, "status", str(found.status), str(found.status) === "FAILURE" ? "failure" : "");
    if (found.details) row(t, "details", cut(str(found.details), 2000));
    if (found.reason) row(t, "reason", cut(str(found.reason), 2000), "failure");
    for (const [k, v] of Object.entries(found.extra || {})) row(t, k, cut(str(v), 2000));
    if (found.children) row(t, "children", String(found.children.length));
  }
  function showBlackboard(doc) {
    const t = $("blackboard");
    clear(t);
    const keys = Object.keys(doc.blackboard || {}).sort();
    keys.slice(0, MAX_BOARD).forEach((k) => {
      let v;
      try { v = JSON.stringify(doc.blackboard[k]); } catch (e) { v = "?"; }
      row(t, k, cut(v === undefined ? "undefined" : v, MAX_VALUE));
    });
    if (keys.length > MAX_BOARD) row(t, "…", (keys.length - MAX_BOARD) + " more");
    if (!keys.length) row(t, "", "(empty)");
  }
  function showStats(doc) {
    const t = $("stats");
    clear(t);
    const s = Object.assign({}, doc.stats || {});
    const d = state.diag || {};
    for (const k of ["tick_rate_hz", "achieved_rate_hz", "tick_ms_last", "tick_ms_worst", "overruns", "ticks", "early_ticks", "runs"]) {
      if (d[k] !== undefined && d[k] !== "") s[k] = d[k];
    }
    const names = { tick_rate_hz: "rate set (Hz)", achieved_rate_hz: "rate (Hz)", tick_ms_last: "last tick (ms)",
      tick_ms_worst: "worst tick (ms)", overruns: "overruns", ticks: "ticks", early_ticks: "early ticks", runs: "runs" };
    for (const [k, label] of Object.entries(names)) if (s[k] !== undefined) row(t, label, str(s[k]), k === "overruns" && Number(s[k]) > 0 ? "failure" : "");
    if (d.message) row(t, "diagnostics", cut(str(d.level) + ": " + str(d.message), 300));
  }
  function showMachines(doc) {
    const box = $("machines");
    clear(box);
    let any = false;
    if (doc.root) walk(doc.root, (item) => {
      const extra = item.extra || {};
      if (str(item.kind) !== "state_machine" && extra.state === undefined) return;
      any = true;
      const div = el("div", { class: "machine" });
      div.dataset.path = str(item.path);
      div.appendChild(el("div", { class: "mname" }, str(item.name) + "  (" + str(extra.transitions || 0) + " transitions)"));
      const ul = el("ul");
      const prefix = str(item.path) + "[";
      const states = [];
      for (const c of item.children || []) {
        const p = str(c.path);
        if (p.startsWith(prefix) && p.endsWith("]")) states.push(p.slice(prefix.length, -1));
      }
      const current = str(extra.state);
      if (current && !states.includes(current)) states.push(current);
      for (const s of states) {
        const li = el("li", { class: "state" + (s === current ? " current" : "") }, s);
        li.dataset.state = s;
        ul.appendChild(li);
      }
      div.appendChild(ul);
      if (extra.last_transitions) {
        const tl = el("div", { class: "transitions" });
        str(extra.last_transitions).split("; ").slice(0, 8).forEach((t) => tl.appendChild(el("div", null, cut(t, 120))));
        div.appendChild(tl);
      }
      box.appendChild(div);
    });
    if (!any) box.appendChild(el("p", { class: "muted" }, "none"));
  }

  // -- a snapshot arrived --------------------------------------------------------------
  function show(doc, receivedAt) {
    state.doc = doc;
    $("executor-title").textContent = str(doc.node) || state.selected || "";
    const sig = structureOf(doc);
    if (sig !== state.signature) {
      state.signature = sig;
      probe.lastSignature = sig.length + ":" + str(doc.loaded_at);
      const fresh = state.fittedFor !== str(doc.node) + "|" + str(doc.tree_file) + "|" + str(doc.loaded_at);
      if (fresh) autoCollapse(doc);
      draw(doc);
      if (fresh) {
        state.fittedFor = str(doc.node) + "|" + str(doc.tree_file) + "|" + str(doc.loaded_at);
        fit();
      }
    }
    if (doc.root) paint(doc);
    showInfo(doc); showBlackboard(doc); showStats(doc); showMachines(doc); showSelected(doc);
    probe.updates.push({ at: Date.now(), received_at: receivedAt || null, status: str(doc.status), tick: doc.tick });
    if (probe.updates.length > MAX_UPDATES) probe.updates.splice(0, probe.updates.length - MAX_UPDATES);
  }

  // -- zoom, pan, fit ------------------------------------------------------------------
  function applyView() {
    const v = state.view;
    $("viewport").setAttribute("transform", `translate(${v.x},${v.y}) scale(${v.k})`);
  }
  function fit() {
    const svg = $("canvas"), g = $("viewport");
    const box = g.getBBox();
    const w = svg.clientWidth || 800, h = svg.clientHeight || 600;
    if (!box.width || !box.height) return;
    const k = Math.min(2, Math.max(0.005, Math.min((w - 40) / box.width, (h - 40) / box.height)));
    state.view = { k: k, x: (w - box.width * k) / 2 - box.x * k, y: 20 - box.y * k };
    applyView();
  }
  function zoomAt(factor, cx, cy) {
    const v = state.view;
    const k = Math.min(4, Math.max(0.005, v.k * factor));
    v.x = cx - (cx - v.x) * (k / v.k); v.y = cy - (cy - v.y) * (k / v.k); v.k = k;
    applyView();
  }
  function centreOn(path) {
    const p = state.items.get(path);
    if (!p) return;
    const m = /translate\(([-\d.e]+),([-\d.e]+)\)/.exec(p.g.getAttribute("transform"));
    if (!m) return;
    const svg = $("canvas"), v = state.view;
    v.k = Math.max(v.k, 0.8);
    v.x = svg.clientWidth / 2 - (Number(m[1]) + p.w / 2) * v.k;
    v.y = svg.clientHeight / 2 - (Number(m[2]) + NODE_H / 2) * v.k;
    applyView();
  }
  function setupCanvas() {
    const svg = $("canvas");
    let drag = null;
    svg.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      const r = svg.getBoundingClientRect();
      zoomAt(ev.deltaY < 0 ? 1.15 : 1 / 1.15, ev.clientX - r.left, ev.clientY - r.top);
    }, { passive: false });
    svg.addEventListener("pointerdown", (ev) => { drag = { x: ev.clientX, y: ev.clientY, vx: state.view.x, vy: state.view.y }; svg.classList.add("dragging"); });
    window.addEventListener("pointermove", (ev) => {
      if (!drag) return;
      state.view.x = drag.vx + ev.clientX - drag.x; state.view.y = drag.vy + ev.clientY - drag.y; applyView();
    });
    window.addEventListener("pointerup", () => { drag = null; svg.classList.remove("dragging"); });
    $("fit").addEventListener("click", fit);
    $("zoom-in").addEventListener("click", () => zoomAt(1.25, svg.clientWidth / 2, svg.clientHeight / 2));
    $("zoom-out").addEventListener("click", () => zoomAt(0.8, svg.clientWidth / 2, svg.clientHeight / 2));
    $("expand").addEventListener("click", () => { state.collapsed.clear(); if (state.doc) { draw(state.doc); paint(state.doc); fit(); } });
    $("collapse").addEventListener("click", () => {
      if (!state.doc || !state.doc.root) return;
      const onPath = onPathSet(state.doc);
      state.collapsed.clear();
      walk(state.doc.root, (item, depth) => {
        if (depth > 0 && item.children && item.children.length && !onPath.has(item.path)) state.collapsed.add(item.path);
      });
      draw(state.doc); paint(state.doc); fit();
    });
    $("search").addEventListener("input", () => applySearch(false));
    $("search").addEventListener("keydown", (ev) => { if (ev.key === "Enter") applySearch(true); });
  }

  // -- search --------------------------------------------------------------------------
  function applySearch(next) {
    const q = $("search").value.trim().toLowerCase();
    state.matches = [];
    if (state.doc && state.doc.root && q) {
      walk(state.doc.root, (item) => { if (str(item.name).toLowerCase().includes(q) || str(item.path).toLowerCase().includes(q)) state.matches.push(str(item.path)); });
    }
    for (const [path, entry] of state.items) entry.g.classList.toggle("match", q !== "" && state.matches.includes(path));
    $("search-count").textContent = q ? state.matches.length + " found" : "";
    if (next && state.matches.length) {
      state.matchIndex = (state.matchIndex + 1) % state.matches.length;
      const path = state.matches[state.matchIndex];
      // Open every collapsed ancestor of the match.
      let opened = false;
      for (const c of Array.from(state.collapsed)) if (path.startsWith(c + "/") || path.startsWith(c + "[")) { state.collapsed.delete(c); opened = true; }
      if (opened) { draw(state.doc); paint(state.doc); }
      centreOn(path);
    }
  }

  // -- the fleet -----------------------------------------------------------------------
  function showFleet(list) {
    state.fleet = list;
    const ul = $("executors");
    clear(ul);
    $("fleet-empty").hidden = list.length > 0;
    for (const f of list) {
      const li = el("li");
      li.dataset.name = str(f.name);
      li.dataset.present = f.present ? "yes" : "no";
      if (!f.present) li.classList.add("gone");
      if (f.name === state.selected) li.classList.add("selected");
      const top = el("div");
      top.appendChild(el("span", { class: "name" }, str(f.name)));
      top.appendChild(document.createTextNode(" "));
      const badge = f.present ? (f.silent ? "silent" : str(f.status)) : (f.gone_at ? "gone" : "not seen yet");
      top.appendChild(el("span", { class: "badge " + badge }, badge));
      li.appendChild(top);
      li.appendChild(el("div", { class: "sub" }, (f.present ? str(f.state) + "  " : badge + "  ") + cut(str(f.tree_file), 80)));
      li.addEventListener("click", () => select(str(f.name)));
      ul.appendChild(li);
    }
    if (!state.selected && list.length) {
      const first = list.find((f) => f.present) || list[0];
      select(str(first.name));
    }
  }

  function select(name) {
    if (name === state.selected && state.source) return;
    state.selected = name;
    state.signature = ""; state.doc = null; state.diag = {}; state.collapsed.clear(); state.picked = null;
    history.replaceState(null, "", "?executor=" + encodeURIComponent(name));
    connect();
    showFleet(state.fleet);
  }

  function connect() {
    if (state.source) state.source.close();
    const url = "/events" + (state.selected ? "?executor=" + encodeURIComponent(state.selected) : "");
    const src = new EventSource(url);
    state.source = src;
    const conn = $("conn");
    src.onopen = () => { conn.textContent = "live"; conn.className = "conn live"; };
    src.onerror = () => { conn.textContent = "reconnecting…"; conn.className = "conn"; };
    src.addEventListener("fleet", (ev) => { showFleet(JSON.parse(ev.data)); });
    src.addEventListener("tree", (ev) => {
      const msg = JSON.parse(ev.data);
      if (msg.name !== state.selected) return;
      show(msg.doc || {}, msg.received_at ? msg.received_at * 1000 : null);
    });
    src.addEventListener("diag", (ev) => {
      const msg = JSON.parse(ev.data);
      if (msg.name !== state.selected) return;
      state.diag = msg.values || {};
      if (state.doc) showStats(state.doc);
    });
  }

  // -- replay --------------------------------------------------------------------------
  const replay = { t: 0, span: [0, 0], playing: false, speed: 1, busy: false, timer: null, want: null };
  async function api(path) {
    const r = await fetch(path, { cache: "no-store" });
    const body = await r.json();
    if (!r.ok) throw new Error(body.error || r.statusText);
    return body;
  }
  function fmtTime(t) { return (t - replay.span[0]).toFixed(3) + " s  (" + new Date(t * 1000).toISOString().replace("T", " ").replace("Z", "") + ")"; }
  async function seek(t) {
    replay.t = Math.min(replay.span[1], Math.max(replay.span[0], t));
    if (replay.busy) { replay.want = replay.t; return; }
    replay.busy = true;
    try {
      let at = replay.t;
      for (;;) {
        const doc = await api("/api/replay/state?t=" + encodeURIComponent(at));
        show(doc, null);
        if (replay.want === null) break;
        at = replay.want; replay.want = null;
      }
    } catch (e) {
      $("info").textContent = "replay: " + e.message;
    } finally { replay.busy = false; }
    const dur = replay.span[1] - replay.span[0] || 1;
    $("scrub").value = String(Math.round(1000 * (replay.t - replay.span[0]) / dur));
    $("time-label").textContent = fmtTime(replay.t);
    const cur = $("strip").querySelector("line.cursor");
    const x = 1000 * (replay.t - replay.span[0]) / dur;
    if (cur) { cur.setAttribute("x1", x); cur.setAttribute("x2", x); }
  }
  async function jump(kind) {
    const q = "t=" + encodeURIComponent(replay.t);
    const ans = kind === "prev" ? await api("/api/replay/prev?" + q)
      : await api("/api/replay/next?" + q + (kind === "failure" ? "&status=FAILURE" : ""));
    if (ans && ans.t !== null && ans.t !== undefined) await seek(ans.t);
  }
  function setPlaying(on) {
    replay.playing = on;
    $("play").textContent = on ? "pause" : "play";
    if (replay.timer) { clearInterval(replay.timer); replay.timer = null; }
    if (on) replay.timer = setInterval(() => {
      if (replay.busy) return;
      if (replay.t >= replay.span[1]) { setPlaying(false); return; }
      seek(replay.t + 0.1 * replay.speed);
    }, 100);
  }
  async function startReplay() {
    $("timeline").hidden = false;
    $("fleet").hidden = true;
    $("conn").textContent = "replay: " + str(state.config.file);
    const info = await api("/api/replay/info");
    replay.span = info.span;
    $("executor-title").textContent = str(info.node || state.config.file);
    const strip = $("strip");
    clear(strip);
    const cells = info.strip || [];
    cells.forEach((s, i) => {
      strip.appendChild(sv("rect", { class: str(s) || "IDLE", x: (1000 * i / cells.length), y: 0, width: 1000 / cells.length + 0.5, height: 10 }));
    });
    const dur = (replay.span[1] - replay.span[0]) || 1;
    for (const run of info.runs || []) {  // each (re)load of a tree: a tick mark on the strip
      const x = 1000 * (Number(run.t) - replay.span[0]) / dur;
      const mark = sv("line", { class: "load", x1: x, x2: x, y1: 0, y2: 10 });
      mark.appendChild(sv("title", null, "tree loaded: " + str(run.tree_file)));
      strip.appendChild(mark);
    }
    strip.appendChild(sv("line", { class: "cursor", x1: 0, x2: 0, y1: 0, y2: 10 }));
    $("play").addEventListener("click", () => setPlaying(!replay.playing));
    $("speed").addEventListener("change", () => { replay.speed = Number($("speed").value) || 1; });
    $("prev").addEventListener("click", () => jump("prev"));
    $("next").addEventListener("click", () => jump("next"));
    $("next-failure").addEventListener("click", () => jump("failure"));
    $("scrub").addEventListener("input", () => {
      const dur = replay.span[1] - replay.span[0];
      seek(replay.span[0] + dur * Number($("scrub").value) / 1000);
    });
    strip.addEventListener("click", (ev) => {
      const r = strip.getBoundingClientRect();
      seek(replay.span[0] + (replay.span[1] - replay.span[0]) * (ev.clientX - r.left) / r.width);
    });
    document.addEventListener("keydown", (ev) => {  // space: play/pause; arrows: previous/next transition
      if (ev.target && ev.target.tagName === "INPUT" && ev.target.type !== "range") return;
      if (ev.key === " ") { ev.preventDefault(); setPlaying(!replay.playing); }
      else if (ev.key === "ArrowLeft") { ev.preventDefault(); jump("prev"); }
      else if (ev.key === "ArrowRight") { ev.preventDefault(); jump("next"); }
    });
    window.btReplay = { seek: seek, jump: jump, state: replay };
    await seek(replay.span[0]);
  }

  async function main() {
    setupCanvas();
    try { state.config = await api("/api/config"); } catch (e) { state.config = { mode: "live" }; }
    if (state.config.mode === "replay") { await startReplay(); return; }
    const wanted = new URLSearchParams(location.search).get("executor");
    if (wanted) state.selected = wanted;
    connect();
  }
  document.addEventListener("DOMContentLoaded", main);
})();
