// The ARTgrid memory page: cells, their Ga1 -> Ga2 categories as pictures, the latest observations, an observe
// form, and live updates over server-sent events. Every value that comes from the service is put into the page
// as a text node or an attribute value, never parsed as HTML.
"use strict";

(() => {
  const SVG_NS = "http://www.w3.org/2000/svg";
  const WORKSPACE = 200;
  const RECENT_LIMIT = 20;
  // Drawn sizes of a category picture and of an observation thumbnail, in CSS pixels (as in page.css).
  const CARD_PX = 150;
  const THUMB_PX = 44;
  // Several replies often arrive together (a batch of observations); one reload serves them all.
  const RELOAD_DELAY_MS = 250;

  const EXAMPLE = [
    { type: "beam", x: 100, y: 110, rotation: 0 },
    { type: "cube", x: 90, y: 90, rotation: 0 },
    { type: "cube", x: 110, y: 90, rotation: 0 },
  ];

  const state = {
    catalog: new Map(),
    cells: [],
    selected: null,
    recent: [],
    flash: null,
    // Part of every prototype URL, so a reset cell whose ids come back with the same counts is not served from cache.
    epoch: Date.now(),
    loads: { cells: 0, tree: 0, recent: 0 },
    timers: new Map(),
    opened: false,
    // Build orders of the selected cell, by id: the latest BuildStatus of each (newest first when shown).
    builds: new Map(),
  };

  const $ = (id) => document.getElementById(id);

  // ---- DOM helpers --------------------------------------------------------------------------------------------

  function el(tag, attrs, ...children) {
    const node = document.createElement(tag);
    setAttrs(node, attrs);
    append(node, children);
    return node;
  }

  function svg(tag, attrs, ...children) {
    const node = document.createElementNS(SVG_NS, tag);
    setAttrs(node, attrs);
    append(node, children);
    return node;
  }

  function setAttrs(node, attrs) {
    for (const [key, value] of Object.entries(attrs || {})) {
      if (value === null || value === undefined || value === false) continue;
      if (key === "class") node.setAttribute("class", String(value));
      else if (key === "dataset") Object.assign(node.dataset, value);
      else node.setAttribute(key, value === true ? "" : String(value));
    }
  }

  function append(node, children) {
    for (const child of children.flat()) {
      if (child === null || child === undefined || child === false) continue;
      node.append(child instanceof Node ? child : document.createTextNode(String(child)));
    }
  }

  function num(value, digits = 1) {
    const n = Number(value);
    return Number.isFinite(n) ? n.toFixed(digits) : "?";
  }

  function finite(value, fallback = 0) {
    const n = Number(value);
    return Number.isFinite(n) ? n : fallback;
  }

  // Only same-origin absolute paths are used as image sources.
  function localUrl(url) {
    return typeof url === "string" && url.startsWith("/") && !url.startsWith("//") ? url : null;
  }

  function cellUrl(cell, rest = "") {
    return `/cells/${encodeURIComponent(cell)}${rest}`;
  }

  // ---- HTTP ---------------------------------------------------------------------------------------------------

  function headers(extra = {}) {
    const token = $("f-token").value.trim();
    return token ? { ...extra, Authorization: `Bearer ${token}` } : extra;
  }

  async function errorText(response) {
    try {
      const body = await response.json();
      if (body && typeof body.message === "string") return `${response.status} ${body.error || ""}: ${body.message}`;
      if (body && body.detail) return `${response.status}: ${JSON.stringify(body.detail)}`;
    } catch (_) {
      // not JSON; the status line says enough
    }
    return `${response.status} ${response.statusText}`;
  }

  async function getJSON(url) {
    const response = await fetch(url, { headers: headers(), cache: "no-store" });
    if (!response.ok) throw new Error(await errorText(response));
    return response.json();
  }

  function later(key, fn) {
    if (state.timers.has(key)) return;
    state.timers.set(
      key,
      setTimeout(() => {
        state.timers.delete(key);
        fn();
      }, RELOAD_DELAY_MS),
    );
  }

  // ---- object drawing -----------------------------------------------------------------------------------------

  function typeOf(id) {
    return state.catalog.get(Number(id)) || null;
  }

  function typeName(id) {
    const t = typeOf(id);
    return t ? t.name : `type ${id}`;
  }

  // Distance from an object's centroid to the farthest point of its footprint.
  function reach(obj) {
    const t = typeOf(obj.type);
    if (!t) return 10;
    if (t.shape === "disc") return finite(t.size[0], 20) / 2;
    return Math.max(...t.polygon.map((p) => Math.hypot(p[0], p[1])));
  }

  // The square part of the workspace a cell's pictures show: every category is centred on the workspace centre
  // (registration), so most of the 200 x 200 is empty; one zoom for the whole cell keeps the pictures comparable.
  function cellView(nodes) {
    const c = WORKSPACE / 2;
    let extent = 0;
    for (const node of nodes) {
      for (const cat of [node.category, ...(node.children || [])]) {
        for (const o of cat.mto || []) {
          extent = Math.max(extent, Math.abs(finite(o.x, c) - c) + reach(o), Math.abs(finite(o.y, c) - c) + reach(o));
        }
      }
    }
    const span = Math.min(WORKSPACE, Math.max(80, Math.ceil(2 * (extent + 10))));
    return { x: c - span / 2, y: c - span / 2, span };
  }

  // A square view around a set of objects (the thumbnails of observations, which are not centred).
  function objectsView(objects) {
    if (!objects || !objects.length) return { x: 0, y: 0, span: WORKSPACE };
    let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
    for (const o of objects) {
      const r = reach(o);
      x0 = Math.min(x0, finite(o.x) - r);
      y0 = Math.min(y0, finite(o.y) - r);
      x1 = Math.max(x1, finite(o.x) + r);
      y1 = Math.max(y1, finite(o.y) + r);
    }
    const span = Math.max(60, x1 - x0, y1 - y0) + 12;
    return { x: (x0 + x1 - span) / 2, y: (y0 + y1 - span) / 2, span };
  }

  function viewBox(view) {
    return `${view.x} ${view.y} ${view.span} ${view.span}`;
  }

  // One object at its pose: x right, y down, rotation counter-clockwise as seen, hence rotate(-angle) in SVG.
  function drawObject(obj, opacity, label, strokeWidth = 1) {
    const t = typeOf(obj.type);
    const x = finite(obj.x);
    const y = finite(obj.y);
    const rotation = finite(obj.rotation);
    const group = svg("g", {
      class: "obj",
      transform: `translate(${x} ${y}) rotate(${-rotation})`,
      opacity: Math.max(0, Math.min(1, finite(opacity, 1))).toFixed(3),
    });
    const style = { fill: t ? t.colour : "#9a9a9a", stroke: "#1d1d1f", "stroke-width": strokeWidth, "fill-opacity": 0.85 };
    if (!t) group.append(svg("circle", { r: 6, ...style }));
    else if (t.shape === "disc") group.append(svg("circle", { r: finite(t.size[0], 20) / 2, ...style }));
    else group.append(svg("polygon", { points: t.polygon.map((p) => `${p[0]},${p[1]}`).join(" "), ...style }));
    group.append(svg("title", {}, label));
    return group;
  }

  function mtoLabel(o) {
    return `${typeName(o.type)} #${o.index}: x ${num(o.x)}, y ${num(o.y)}, ${num(o.rotation)}°, activity ${num(o.activity, 2)}`;
  }

  function overlay(category, view) {
    // Workspace units per screen pixel, so outlines and step badges keep their on-screen size at any zoom.
    const px = view.span / CARD_PX;
    const root = svg("svg", { class: "overlay", viewBox: viewBox(view), "aria-hidden": "true" });
    for (const o of category.mto || []) root.append(drawObject(o, o.activity, mtoLabel(o), px));
    for (const s of category.assembly_sequence || []) {
      const badge = svg("g", { class: "step", transform: `translate(${finite(s.x)} ${finite(s.y)})` });
      badge.append(
        svg("circle", { r: 6 * px, "stroke-width": px }),
        svg("text", { "text-anchor": "middle", dy: "0.36em", "font-size": 9 * px }, String(s.step)),
      );
      badge.append(svg("title", {}, `step ${s.step}: ${typeName(s.type)} at ${num(s.x)}, ${num(s.y)}, ${num(s.rotation)}°`));
      root.append(badge);
    }
    return root;
  }

  function thumbnail(objects) {
    const view = objectsView(objects);
    const px = view.span / THUMB_PX;
    const root = svg("svg", { class: "thumb", viewBox: viewBox(view), "aria-hidden": "true" });
    for (const o of objects || []) {
      root.append(drawObject(o, 1, `${o.name || typeName(o.type)} at ${num(o.x)}, ${num(o.y)}`, px));
    }
    return root;
  }

  // ---- cells --------------------------------------------------------------------------------------------------

  function selectedFromHash() {
    const value = new URLSearchParams(location.hash.slice(1)).get("cell");
    return value || null;
  }

  function select(cell, { push = true } = {}) {
    if (cell === state.selected) return;
    state.selected = cell;
    state.recent = [];
    state.builds = new Map();
    renderBuilds();
    $("b-category").value = "";
    $("b-send").disabled = true;
    $("b-target").textContent = "Choose \u201cBuild\u201d on a Ga2 category that has an assembly sequence.";
    if (push) history.replaceState(null, "", `#cell=${encodeURIComponent(cell)}`);
    if (!$("f-cell").dataset.touched) $("f-cell").value = cell;
    renderCells();
    renderRecent();
    loadTree();
    loadRecent();
  }

  async function loadCells() {
    const ticket = ++state.loads.cells;
    let cells;
    try {
      cells = await getJSON("/cells");
    } catch (err) {
      if (ticket === state.loads.cells) showTreeMessage(`Could not list the cells: ${err.message}`);
      return;
    }
    if (ticket !== state.loads.cells) return;
    state.cells = Array.isArray(cells) ? cells : [];
    const names = state.cells.map((c) => c.name);
    if (!state.selected || (!names.includes(state.selected) && names.length)) {
      const wanted = selectedFromHash();
      if (wanted && names.includes(wanted)) select(wanted, { push: false });
      else if (names.length) select(names[0]);
    }
    renderCells();
  }

  function renderCells() {
    const nav = $("cells");
    nav.replaceChildren();
    for (const c of state.cells) {
      const button = el(
        "button",
        { type: "button", class: "cell", "aria-pressed": c.name === state.selected ? "true" : "false", dataset: { cell: c.name } },
        el("span", { class: "cell-name" }, c.name),
        el("span", { class: "cell-counts" }, `${c.ga1_categories} Ga1 · ${c.ga2_categories} Ga2 · ${c.observations} obs`),
      );
      button.addEventListener("click", () => select(c.name));
      nav.append(button);
    }
    const current = state.cells.find((c) => c.name === state.selected);
    $("memory-cell").textContent = state.selected || "";
    $("memory-counts").textContent = current
      ? `${current.ga1_categories} Ga1 and ${current.ga2_categories} Ga2 categories from ${current.observations} observations`
      : "";
  }

  // ---- categories ---------------------------------------------------------------------------------------------

  function showTreeMessage(text) {
    $("tree").replaceChildren(el("p", { class: "empty" }, text));
    const note = $("view-note");
    if (note) note.textContent = "";
  }

  async function loadTree() {
    const cell = state.selected;
    if (!cell) return;
    const ticket = ++state.loads.tree;
    let tree;
    try {
      tree = await getJSON(cellUrl(cell, "/categories"));
    } catch (err) {
      if (ticket === state.loads.tree) showTreeMessage(`Could not load the categories of ${cell}: ${err.message}`);
      return;
    }
    if (ticket !== state.loads.tree || cell !== state.selected) return;
    renderTree(tree);
  }

  function card(category, level, view) {
    const id = category.id;
    const url = localUrl(category.prototype_url);
    const picture = el("div", { class: "pic" });
    if (url) {
      const img = el("img", {
        src: `${url}${url.includes("?") ? "&" : "?"}v=${encodeURIComponent(`${category.count}-${state.epoch}`)}`,
        alt: `Prototype of Ga${level} category ${id}`,
        decoding: "async",
      });
      // The whole 200 x 200 prototype, scaled and shifted so the card shows the same square as the overlay.
      const scale = (100 * WORKSPACE) / view.span;
      img.style.width = `${scale}%`;
      img.style.height = `${scale}%`;
      img.style.left = `${(-100 * view.x) / view.span}%`;
      img.style.top = `${(-100 * view.y) / view.span}%`;
      img.addEventListener("error", () => picture.classList.add("broken"), { once: true });
      picture.append(img);
    }
    picture.append(overlay(category, view));
    const steps = category.assembly_sequence || [];
    const caption = el(
      "figcaption",
      {},
      el("span", { class: "cat-id" }, `Ga${level} #${id}`),
      el("span", { class: "count", title: "Learning events that resonated with it" }, `n = ${category.count}`),
    );
    const figure = el(
      "figure",
      { class: `card level-${level}`, dataset: { level: String(level), id: String(id) } },
      picture,
      caption,
    );
    if (level === 2 && steps.length) {
      figure.append(
        el(
          "ol",
          { class: "steps", "aria-label": `Assembly sequence of Ga2 category ${id}` },
          steps.map((s) => el("li", { title: `${num(s.x)}, ${num(s.y)}, ${num(s.rotation)}°` }, typeName(s.type))),
        ),
      );
      const build = el("button", { type: "button", class: "build-btn", dataset: { category: String(id) } }, "Build");
      build.addEventListener("click", () => chooseBuild(id, steps.length));
      figure.append(build);
    }
    const flash = state.flash;
    if (flash && flash.cell === state.selected && flash.level === level && flash.id === id) figure.classList.add("hit");
    return figure;
  }

  function renderTree(tree) {
    const root = $("tree");
    const nodes = Array.isArray(tree.tree) ? tree.tree : [];
    if (!nodes.length) {
      showTreeMessage(`${tree.cell} has no categories yet.`);
      return;
    }
    const view = cellView(nodes);
    const rows = nodes.map((node) => {
      const children = Array.isArray(node.children) ? node.children : [];
      return el(
        "div",
        { class: "ga1-row", dataset: { ga1: String(node.category.id) } },
        card(node.category, 1, view),
        el("div", { class: "ga2-list" }, children.map((c) => card(c, 2, view))),
      );
    });
    root.replaceChildren(...rows);
    $("view-note").textContent =
      view.span < WORKSPACE ? `pictures show the central ${view.span} × ${view.span} of the 200 × 200 workspace` : "";
    state.flash = null;
  }

  // ---- latest observations ------------------------------------------------------------------------------------

  async function loadRecent() {
    const cell = state.selected;
    if (!cell) return;
    const ticket = ++state.loads.recent;
    let replies;
    try {
      replies = await getJSON(`/page${cellUrl(cell, `/recent?limit=${RECENT_LIMIT}`)}`);
    } catch (_) {
      return; // the tree shows the error of this cell already
    }
    if (ticket !== state.loads.recent || cell !== state.selected) return;
    // Replies that arrived live while this request was out are newer than the snapshot; keep them on top.
    const live = state.recent.filter((r) => r._seen);
    const known = new Set(live.map(replyKey));
    state.recent = live.concat(replies.filter((r) => !known.has(replyKey(r)))).slice(0, RECENT_LIMIT);
    renderRecent();
  }

  function replyKey(r) {
    // Recognitions have no log row; their content stands in for an id.
    return r.observation_id === null || r.observation_id === undefined
      ? `r:${JSON.stringify([r.objects, r.ga1, r.ga2])}`
      : `o:${r.observation_id}`;
  }

  function levelText(name, outcome) {
    if (!outcome || outcome.category === null || outcome.category === undefined) return `${name} none`;
    const verdict = outcome.created ? "new" : outcome.passed ? "✓" : "✗";
    return `${name} #${outcome.category} ${verdict} ${num(outcome.score, 2)}`;
  }

  function renderRecent() {
    const list = $("recent");
    list.replaceChildren();
    if (!state.recent.length) {
      list.append(el("li", { class: "empty" }, state.selected ? "No observations yet." : "—"));
      return;
    }
    for (const r of state.recent) {
      const when = r._seen ? new Date(r._seen).toLocaleTimeString() : "";
      const label = r.mode === "learn" && r.observation_id !== null ? `#${r.observation_id}` : r.mode;
      list.append(
        el(
          "li",
          { class: `obs mode-${r.mode === "learn" ? "learn" : "recognize"}`, dataset: { ga1: String(r.ga1?.category ?? ""), ga2: String(r.ga2?.category ?? "") } },
          thumbnail(r.objects),
          el(
            "div",
            { class: "obs-text" },
            el("div", { class: "obs-head" }, el("strong", {}, label), " ", el("span", { class: "muted" }, `${(r.objects || []).length} objects ${when}`)),
            el("div", { class: "obs-cats" }, levelText("Ga1", r.ga1), " → ", levelText("Ga2", r.ga2)),
          ),
        ),
      );
    }
  }

  // ---- live updates -------------------------------------------------------------------------------------------

  function setLive(mode) {
    const badge = $("live");
    badge.dataset.state = mode;
    badge.textContent = mode;
  }

  function onReply(reply) {
    later("cells", loadCells);
    if (!state.selected) {
      select(reply.cell);
      return;
    }
    if (reply.cell !== state.selected) return;
    reply._seen = Date.now();
    state.recent = [reply, ...state.recent].slice(0, RECENT_LIMIT);
    renderRecent();
    if (reply.mode === "learn" && reply.ga2 && reply.ga2.category !== null) {
      state.flash = { cell: reply.cell, level: 2, id: reply.ga2.category };
      later("tree", loadTree);
    }
  }

  function refreshAll() {
    state.epoch = Date.now();
    loadCells();
    loadTree();
    loadRecent();
  }

  function connect() {
    const source = new EventSource("/events");
    source.addEventListener("open", () => {
      setLive("live");
      // Replies sent while the stream was down are not replayed; reloading catches up on them.
      if (state.opened) refreshAll();
      state.opened = true;
    });
    source.addEventListener("error", () => {
      if (source.readyState === EventSource.CLOSED) {
        setLive("offline");
        setTimeout(connect, 5000);
      } else {
        setLive("reconnecting");
      }
    });
    source.addEventListener("observe", (event) => {
      let reply;
      try {
        reply = JSON.parse(event.data);
      } catch (_) {
        return;
      }
      onReply(reply);
    });
    source.addEventListener("build", (event) => {
      let status;
      try {
        status = JSON.parse(event.data);
      } catch (_) {
        return;
      }
      onBuild(status);
    });
    source.addEventListener("resync", refreshAll);
  }

  // ---- build orders -------------------------------------------------------------------------------------------

  function chooseBuild(category, steps) {
    $("b-category").value = String(category);
    $("b-target").textContent = `Ga2 #${category} of ${state.selected} (${steps} steps)`;
    $("b-send").disabled = false;
    $("build-panel").scrollIntoView({ block: "nearest" });
  }

  function buildSource() {
    return document.querySelector('input[name="b-source"]:checked').value;
  }

  function readBase64(file) {
    return new Promise((resolve, reject) => {
      const reader = new FileReader();
      reader.onload = () => resolve(String(reader.result).replace(/^data:[^,]*,/, ""));
      reader.onerror = () => reject(reader.error);
      reader.readAsDataURL(file);
    });
  }

  function showBuildReply(nodes, isError) {
    const box = $("build-reply");
    box.hidden = false;
    box.classList.toggle("error", isError);
    box.replaceChildren(...nodes);
  }

  async function submitBuild(event) {
    event.preventDefault();
    const cell = state.selected;
    const category = Number($("b-category").value);
    if (!cell || !Number.isInteger(category)) return;
    const body = { category };
    if (buildSource() === "image") {
      const file = $("b-image").files[0];
      if (!file) {
        showBuildReply([el("p", {}, "Choose an image of the supply area first.")], true);
        return;
      }
      body.parts_image = { encoding: file.type === "image/jpeg" ? "image/jpeg" : "image/png", data: await readBase64(file) };
    } else {
      const latest = state.recent[0];
      if (!latest || !Array.isArray(latest.objects)) {
        showBuildReply([el("p", {}, "This cell has no observation yet to take the parts from.")], true);
        return;
      }
      body.parts = latest.objects.map((o) => ({ type: o.type, x: o.x, y: o.y, rotation: o.rotation }));
    }
    const x = $("b-x").value, y = $("b-y").value;
    if (x !== "" && y !== "") body.origin = { x: Number(x), y: Number(y), rotation: Number($("b-rot").value || 0) };
    const button = $("b-send");
    button.disabled = true;
    try {
      const response = await fetch(cellUrl(cell, "/build"), {
        method: "POST",
        headers: headers({ "Content-Type": "application/json" }),
        body: JSON.stringify(body),
      });
      if (!response.ok) {
        showBuildReply([el("p", {}, `The service refused the build: ${await errorText(response)}`)], true);
        return;
      }
      const order = await response.json();
      showBuildReply([el("p", {}, `Order ${order.order_id} sent to the bridge: ${order.assembly_sequence.length} steps.`)], false);
      if (!state.builds.has(order.order_id)) {
        onBuild({ order_id: order.order_id, cell, category: order.category, state: "sent", steps_done: 0, of: order.assembly_sequence.length, events: [] });
      }
    } catch (err) {
      showBuildReply([el("p", {}, `Could not reach the service: ${err.message}`)], true);
    } finally {
      button.disabled = false;
    }
  }

  function onBuild(status) {
    if (!status || status.cell !== state.selected) return;
    state.builds.delete(status.order_id);
    state.builds.set(status.order_id, status);
    renderBuilds();
  }

  function renderBuilds() {
    const list = $("builds");
    const items = [...state.builds.values()].reverse();
    if (!items.length) {
      list.replaceChildren(el("li", { class: "empty" }, "None yet."));
      return;
    }
    list.replaceChildren(
      ...items.map((b) => {
        const events = Array.isArray(b.events) ? b.events : [];
        const last = events.length ? events[events.length - 1] : null;
        const lastText = last ? `${last.kind}${last.step ? ` ${last.step}` : ""}${last.message ? `: ${last.message}` : ""}` : "";
        return el(
          "li",
          { class: `build state-${b.state}`, dataset: { order: b.order_id, state: b.state } },
          el("strong", {}, b.order_id),
          " ",
          el("span", { class: "build-state" }, b.state),
          " ",
          el("progress", { max: String(b.of || 1), value: String(b.steps_done || 0) }),
          " ",
          el("span", { class: "muted" }, `${b.steps_done || 0}/${b.of || 0}`),
          el("div", { class: "muted build-event" }, b.error ? `error: ${b.error}` : lastText),
        );
      }),
    );
  }

  // ---- the observe form ---------------------------------------------------------------------------------------

  function sourceKind() {
    return document.querySelector('input[name="source"]:checked').value;
  }

  function showReply(nodes, isError) {
    const box = $("reply");
    box.hidden = false;
    box.classList.toggle("error", Boolean(isError));
    box.dataset.state = isError ? "error" : "done";
    box.replaceChildren(...nodes);
  }

  function outcomeLine(name, o) {
    if (!o) return el("li", {}, `${name}: none`);
    const what = o.category === null ? "no category" : `category ${o.category}${o.created ? " (new)" : ""}`;
    return el(
      "li",
      {},
      el("strong", {}, `${name} → ${what}`),
      ` m ${num(o.resonance, 3)}, m' ${num(o.score, 3)} ${o.passed ? "≥" : "<"} ρ ${num(o.vigilance, 2)}`,
    );
  }

  function replySummary(r) {
    return [
      el(
        "p",
        { class: "reply-head" },
        el("span", { class: `badge ${r.recognized ? "ok" : "new"}` }, r.recognized ? "recognized" : "not recognized"),
        ` ${r.cell} · ${r.mode}${r.observation_id !== null ? ` · observation #${r.observation_id}` : ""}${r.cell_created ? " · cell created" : ""}`,
      ),
      el("ul", { class: "outcomes" }, outcomeLine("Ga1", r.ga1), outcomeLine("Ga2", r.ga2)),
      el("p", { class: "muted" }, `${(r.objects || []).length} objects seen; ${(r.assembly_sequence || []).length} assembly steps`),
      el("details", {}, el("summary", {}, "Reply JSON"), el("pre", {}, JSON.stringify(r, null, 2))),
    ];
  }

  async function submit(event) {
    event.preventDefault();
    const cell = $("f-cell").value.trim();
    const mode = $("f-mode").value;
    let request;
    if (sourceKind() === "objects") {
      let parsed;
      try {
        parsed = JSON.parse($("f-objects").value);
      } catch (err) {
        showReply([el("p", {}, `The object list is not valid JSON: ${err.message}`)], true);
        return;
      }
      const body = Array.isArray(parsed) ? { objects: parsed } : parsed && typeof parsed === "object" ? { ...parsed } : null;
      if (!body) {
        showReply([el("p", {}, "Give a JSON list of objects or an object with an 'objects' list.")], true);
        return;
      }
      body.cell = cell;
      body.mode = mode;
      request = { method: "POST", headers: headers({ "Content-Type": "application/json" }), body: JSON.stringify(body) };
    } else {
      const file = $("f-image").files[0];
      if (!file) {
        showReply([el("p", {}, "Choose a PNG or JPEG image first.")], true);
        return;
      }
      const form = new FormData();
      form.append("cell", cell);
      form.append("mode", mode);
      form.append("image", file, file.name);
      request = { method: "POST", headers: headers(), body: form };
    }
    const button = $("f-send");
    button.disabled = true;
    $("reply").dataset.state = "sending";
    try {
      const response = await fetch("/observe", request);
      if (!response.ok) {
        showReply([el("p", {}, `The service refused the observation: ${await errorText(response)}`)], true);
        return;
      }
      const reply = await response.json();
      showReply(replySummary(reply), false);
      // Show the cell the observation went to; a new cell is listed once the cell list reloads.
      later("cells", loadCells);
      select(reply.cell);
    } catch (err) {
      showReply([el("p", {}, `Could not reach the service: ${err.message}`)], true);
    } finally {
      button.disabled = false;
    }
  }

  function setupForm() {
    $("f-objects").value = JSON.stringify(EXAMPLE, null, 2);
    $("f-cell").addEventListener("input", () => {
      $("f-cell").dataset.touched = "1";
    });
    for (const radio of document.querySelectorAll('input[name="source"]')) {
      radio.addEventListener("change", () => {
        const objects = sourceKind() === "objects";
        $("src-objects").hidden = !objects;
        $("src-image").hidden = objects;
      });
    }
    $("observe-form").addEventListener("submit", submit);
    $("build-form").addEventListener("submit", submitBuild);
    for (const radio of document.querySelectorAll('input[name="b-source"]')) {
      radio.addEventListener("change", () => {
        $("b-src-image").hidden = buildSource() !== "image";
      });
    }
    $("show-mto").addEventListener("change", (e) => document.body.classList.toggle("hide-mto", !e.target.checked));
  }

  // ---- start --------------------------------------------------------------------------------------------------

  async function loadCatalog() {
    try {
      const payload = await getJSON("/page/catalog.json");
      for (const t of payload.types || []) state.catalog.set(Number(t.id), t);
    } catch (_) {
      // objects are then drawn as grey discs; the rest of the page works
    }
    const legend = $("legend");
    legend.replaceChildren(
      ...[...state.catalog.values()].map((t) => {
        const sample = svg("svg", { viewBox: "-22 -14 44 28", class: "swatch", "aria-hidden": "true" }, drawObject({ type: t.id, x: 0, y: 0, rotation: 0 }, 1, t.name));
        return el("span", { class: "legend-item" }, sample, `${t.name} ${t.id}`);
      }),
      el("span", { class: "legend-item muted" }, "opacity = activity · numbers = assembly steps"),
      el("span", { class: "legend-item muted", id: "view-note" }),
    );
  }

  async function start() {
    setupForm();
    window.addEventListener("hashchange", () => {
      const wanted = selectedFromHash();
      if (wanted) select(wanted, { push: false });
    });
    await loadCatalog();
    await loadCells();
    renderRecent();
    connect();
  }

  document.addEventListener("DOMContentLoaded", start);
})();
