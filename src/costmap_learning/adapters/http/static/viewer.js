// costmap_learning viewer: plain JavaScript over the HTTP API (no build step, no library).
//
// Frames: every position is in the map frame of the demonstrations, metres; yaws are radians, 0 along +x,
// counter-clockwise. The table is seen from above. When it is longer along y than along x it is drawn turned
// a quarter turn clockwise (+y to the right, +x down), otherwise +x to the right and +y up; the canvas says
// which, and the drawing is never mirrored.
//
// Raster convention (as the API's): values[row * columns + col] covers
// x in [x0 + col * r, x0 + (col + 1) * r), y in [y0 + row * r, y0 + (row + 1) * r).
"use strict";

(function () {
  const MARGIN_M = 0.12;        // drawn around the table, metres
  const PAD_PX = 28;            // canvas padding for the axis labels
  const GRAB_M = 0.03;          // smallest grab radius around a placed object's centre, metres
  const DRAG_PX = 3;            // a press that moves further than this is a drag, not a click
  const ARROW_M = 0.05;         // length of a sampled pose's arrow, metres

  // Viridis-like ramp for weights, inferno-like for the heat map (stops in [0, 1]).
  const WEIGHT_RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const HALO = "rgba(30, 30, 30, 0.6)";
  const FAINT_HALO = "rgba(30, 30, 30, 0.3)";
  const HEAT_RAMP = [[40, 11, 84], [136, 34, 106], [212, 72, 66], [249, 142, 9], [252, 255, 164]];

  const $ = (id) => document.getElementById(id);

  const state = {
    groups: [],
    methods: [],
    table: null,
    model: null,            // /api/model for the current group and method
    placed: [],             // {id, object_type, x, y, yaw}
    nextId: 1,
    rev: 0,                 // increases with every change of the question
    shownRev: -1,
    inFlight: false,
    loading: 0,             // /api/model requests in flight
    lastRequest: null,
    lastAnswer: null,
    lastRaster: null,
    lastRasterRequest: null,
    lastSamples: null,
    lastError: "",
    demo: null,             // {steps, timer} while "Set the table" runs
    demoDelay: 450,         // milliseconds between two placed objects
  };

  // ---- HTTP ------------------------------------------------------------------------------------------

  async function api(path, body) {
    const init = body === undefined ? {} : {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    };
    let response;
    try {
      response = await fetch(path, init);
    } catch (e) {
      throw new ApiError(0, `cannot reach the server (${e.message})`);
    }
    let data = null;
    try {
      data = await response.json();
    } catch (e) {
      data = null;
    }
    if (!response.ok) {
      let detail = data && data.detail !== undefined ? data.detail : response.statusText;
      if (typeof detail !== "string") detail = JSON.stringify(detail);
      throw new ApiError(response.status, detail);
    }
    return data;
  }

  class ApiError extends Error {
    constructor(status, detail) {
      super(detail);
      this.status = status;
    }
  }

  function query(params) {
    const q = new URLSearchParams();
    for (const [k, v] of Object.entries(params)) if (v !== "" && v !== undefined && v !== null) q.set(k, v);
    const s = q.toString();
    return s ? `?${s}` : "";
  }

  // ---- selection -------------------------------------------------------------------------------------

  const LEVELS = ["kitchen", "human", "table", "context"];

  function selectedGroup() {
    const g = {};
    for (const level of LEVELS) g[level] = $(level).value;
    return g;
  }

  function methodParam() {
    return state.methods.length ? $("method").value : "";
  }

  function groupMatches(g, wanted, levels) {
    return levels.every((level) => g[level] === wanted[level]);
  }

  function fillSelect(select, values, keep) {
    const old = keep !== undefined ? keep : select.value;
    select.replaceChildren(...values.map((v) => new Option(v === "" ? "(none)" : v, v)));
    if (values.includes(old)) select.value = old;
  }

  // Each level offers the names that exist given the levels before it, so every choice is a real group.
  function fillGroupSelectors() {
    const wanted = selectedGroup();
    for (let i = 0; i < LEVELS.length; i++) {
      const before = LEVELS.slice(0, i);
      const names = [...new Set(state.groups.filter((g) => groupMatches(g, wanted, before)).map((g) => g[LEVELS[i]]))];
      names.sort();
      fillSelect($(LEVELS[i]), names, wanted[LEVELS[i]]);
      wanted[LEVELS[i]] = $(LEVELS[i]).value;
    }
  }

  function currentGroupEntry() {
    const wanted = selectedGroup();
    return state.groups.find((g) => groupMatches(g, wanted, LEVELS)) || null;
  }

  function fillTypeSelectors() {
    const entry = currentGroupEntry();
    const types = entry ? entry.items.map((i) => i.object_type) : [];
    const requested = $("requested");
    const place = $("place-type");
    const keep = (select, wishes) => (types.includes(select.value) ? select.value : preferred(types, wishes));
    fillSelect(requested, types, keep(requested, ["SpoonSoup", "SpoonDessert"]));
    fillSelect(place, types, keep(place, ["BowlLarge", "PlateClassic28"]));
    for (const opt of requested.options) {
      const item = entry && entry.items.find((i) => i.object_type === opt.value);
      if (item) opt.textContent = `${item.object_type} (${item.n_samples})`;
    }
  }

  function preferred(types, wishes) {
    for (const w of wishes) if (types.includes(w)) return w;
    return types[0];
  }

  // ---- the view transform ------------------------------------------------------------------------------

  // world -> canvas (CSS pixels): px = a x + c y + e, py = b x + d y + f
  let M = { a: 1, b: 0, c: 0, d: -1, e: 0, f: 0 };
  let rotated = false;

  function layout() {
    const canvas = $("canvas");
    const t = state.table;
    if (!t) return;
    const cssWidth = canvas.clientWidth || 960;
    const xmin = t.x_min - MARGIN_M, xmax = t.x_max + MARGIN_M, ymin = t.y_min - MARGIN_M, ymax = t.y_max + MARGIN_M;
    rotated = (t.y_max - t.y_min) > (t.x_max - t.x_min);
    const across = rotated ? ymax - ymin : xmax - xmin;   // drawn left to right
    const down = rotated ? xmax - xmin : ymax - ymin;     // drawn top to bottom
    const s = (cssWidth - 2 * PAD_PX) / across;
    const cssHeight = Math.round(down * s + 2 * PAD_PX);
    const dpr = window.devicePixelRatio || 1;
    canvas.style.height = `${cssHeight}px`;
    canvas.width = Math.round(cssWidth * dpr);
    canvas.height = Math.round(cssHeight * dpr);
    if (rotated) {   // +y right, +x down
      M = { a: 0, b: s, c: s, d: 0, e: PAD_PX - s * ymin, f: PAD_PX - s * xmin };
    } else {         // +x right, +y up
      M = { a: s, b: 0, c: 0, d: -s, e: PAD_PX - s * xmin, f: PAD_PX + s * ymax };
    }
    $("frame-note").textContent = rotated
      ? "Map frame, metres: +x points down, +y points right (seen from above)."
      : "Map frame, metres: +x points right, +y points up (seen from above).";
  }

  function worldToCanvas(x, y) {
    return [M.a * x + M.c * y + M.e, M.b * x + M.d * y + M.f];
  }

  function canvasToWorld(px, py) {
    const det = M.a * M.d - M.b * M.c;
    const u = px - M.e, v = py - M.f;
    return [(M.d * u - M.c * v) / det, (-M.b * u + M.a * v) / det];
  }

  function scale() {
    return Math.hypot(M.a, M.b);
  }

  // Sets ctx so that drawing in world metres lands on the canvas.
  function worldTransform(ctx) {
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr * M.a, dpr * M.b, dpr * M.c, dpr * M.d, dpr * M.e, dpr * M.f);
  }

  function pixelTransform(ctx) {
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }

  // ---- colours -------------------------------------------------------------------------------------------

  function ramp(stops, t) {
    const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
    const i = Math.min(stops.length - 2, Math.floor(x));
    const f = x - i;
    return stops[i].map((c, k) => Math.round(c + f * (stops[i + 1][k] - c)));
  }

  function rgb(c, alpha) {
    return alpha === undefined ? `rgb(${c[0]},${c[1]},${c[2]})` : `rgba(${c[0]},${c[1]},${c[2]},${alpha})`;
  }

  // ---- drawing -------------------------------------------------------------------------------------------

  const TABLE_FILL = "rgb(222, 196, 150)";

  function draw() {
    const canvas = $("canvas");
    const ctx = canvas.getContext("2d");
    pixelTransform(ctx);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const t = state.table;
    if (!t) return;

    worldTransform(ctx);
    ctx.fillStyle = TABLE_FILL;
    ctx.fillRect(t.x_min, t.y_min, t.x_max - t.x_min, t.y_max - t.y_min);
    ctx.lineWidth = 2 / scale();
    ctx.strokeStyle = "rgb(140, 110, 70)";
    ctx.strokeRect(t.x_min, t.y_min, t.x_max - t.x_min, t.y_max - t.y_min);

    drawHeat(ctx);
    drawLearnedComponents(ctx);
    drawAnswerComponents(ctx);
    drawSeats(ctx);
    drawSamples(ctx);
    drawPlaced(ctx);
    drawFrame(ctx);
  }

  function drawHeat(ctx) {
    const r = state.lastRaster;
    if (!r || !r.rows || !r.columns) return;
    const off = document.createElement("canvas");
    off.width = r.columns;
    off.height = r.rows;
    const octx = off.getContext("2d");
    const img = octx.createImageData(r.columns, r.rows);
    for (let i = 0; i < r.values.length; i++) {
      const v = r.values[i];
      if (!(v > 1e-3)) continue;
      const c = ramp(HEAT_RAMP, Math.sqrt(v));
      img.data[4 * i] = c[0];
      img.data[4 * i + 1] = c[1];
      img.data[4 * i + 2] = c[2];
      img.data[4 * i + 3] = Math.round(255 * (0.25 + 0.65 * Math.sqrt(v)));
    }
    octx.putImageData(img, 0, 0);
    // Image pixel (col, row) -> world (x0 + col r, y0 + row r): rows run along +y, as the raster's.
    const [x0, y0] = r.bottom_left;
    const res = r.resolution;
    const dpr = window.devicePixelRatio || 1;
    ctx.save();
    ctx.setTransform(
      dpr * M.a * res, dpr * M.b * res, dpr * M.c * res, dpr * M.d * res,
      dpr * (M.a * x0 + M.c * y0 + M.e), dpr * (M.b * x0 + M.d * y0 + M.f),
    );
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(off, 0, 0);
    ctx.restore();
  }

  // The 3-sigma ellipse of a 2x2 covariance: half axes and the angle of the first, in the world frame.
  function ellipseOf(cov, nSigma) {
    const a = cov[0][0], b = (cov[0][1] + cov[1][0]) / 2, d = cov[1][1];
    const mid = (a + d) / 2, diff = Math.hypot((a - d) / 2, b);
    const l1 = Math.max(mid + diff, 0), l2 = Math.max(mid - diff, 0);
    const angle = Math.atan2(l1 - a, b || 1e-300);
    return { rx: nSigma * Math.sqrt(l1), ry: nSigma * Math.sqrt(l2), angle: b === 0 ? (a >= d ? 0 : Math.PI / 2) : angle };
  }

  // The 3-sigma ellipse over a dark halo, so that light (yellow, high-weight) outlines show on the table; the
  // dashed outlines of the other types get a fainter one and stay in the background.
  function strokeEllipse(ctx, mean, cov) {
    const e = ellipseOf(cov, 3);
    ctx.beginPath();
    ctx.ellipse(mean[0], mean[1], Math.max(e.rx, 1e-4), Math.max(e.ry, 1e-4), e.angle, 0, 2 * Math.PI);
    const dashed = ctx.getLineDash().length > 0;
    const colour = ctx.strokeStyle, width = ctx.lineWidth;
    ctx.strokeStyle = dashed ? FAINT_HALO : HALO;
    ctx.lineWidth = width + (dashed ? 1 : 2) / scale();
    ctx.stroke();
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.stroke();
  }

  function drawLearnedComponents(ctx) {
    if (!state.model) return;
    const requested = $("requested").value;
    const every = $("all-types").checked;
    const px = 1 / scale();
    for (const [type, item] of Object.entries(state.model.items)) {
      const own = type === requested;
      if (!own && !every) continue;
      for (const c of item.components) {
        ctx.strokeStyle = rgb(ramp(WEIGHT_RAMP, c.weight), own ? 0.95 : 0.45);
        ctx.lineWidth = (own ? 1.6 : 1) * px;
        ctx.setLineDash(own ? [] : [4 * px, 3 * px]);
        strokeEllipse(ctx, c.mean, c.covariance);
      }
    }
    ctx.setLineDash([]);
  }

  function drawAnswerComponents(ctx) {
    const answer = state.lastAnswer;
    if (!answer) return;
    const px = 1 / scale();
    for (const c of answer.components) {
      ctx.strokeStyle = rgb(ramp(WEIGHT_RAMP, c.weight));
      ctx.lineWidth = 3 * px;
      strokeEllipse(ctx, c.mean, c.covariance);
      const m = c.orientation.mean;
      ctx.beginPath();
      ctx.moveTo(c.mean[0], c.mean[1]);
      ctx.lineTo(c.mean[0] + 2 * ARROW_M * Math.cos(m), c.mean[1] + 2 * ARROW_M * Math.sin(m));
      ctx.stroke();
    }
    pixelTransform(ctx);
    ctx.font = "bold 12px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    for (const c of answer.components) {
      // Above the ellipse: its half height on the canvas is 3 sqrt of the canvas-frame variance of py.
      const [x, y] = worldToCanvas(c.mean[0], c.mean[1]);
      const cv = c.covariance;
      const varPy = M.b * M.b * cv[0][0] + M.b * M.d * (cv[0][1] + cv[1][0]) + M.d * M.d * cv[1][1];
      label(ctx, `${c.index}: w ${c.weight.toFixed(2)}`, x, y - 3 * Math.sqrt(Math.max(varPy, 0)) - 9);
    }
    worldTransform(ctx);
  }

  // Centred text with a light halo, kept inside the canvas.
  function label(ctx, text, x, y) {
    const half = ctx.measureText(text).width / 2 + 2;
    const width = $("canvas").clientWidth;
    x = Math.min(Math.max(x, half), Math.max(half, width - half));
    ctx.lineWidth = 3;
    ctx.strokeStyle = "rgba(255,255,255,0.85)";
    ctx.strokeText(text, x, y);
    ctx.fillStyle = "#111";
    ctx.fillText(text, x, y);
  }

  // Seats come with issue 11: {x, y, facing} (the seat frame's +x, into the table, rad) or {x, y, yaw};
  // {origin|position|mean: [x, y]} is read too.
  function seatPose(seat) {
    const p = seat.origin || seat.position || seat.mean || seat.center || [seat.x, seat.y];
    const x = Number(p[0]), y = Number(p[1]);
    if (!Number.isFinite(x) || !Number.isFinite(y)) return null;
    const yaw = Number([seat.facing, seat.yaw, seat.theta].find((v) => v !== undefined));
    return { x, y, yaw: Number.isFinite(yaw) ? yaw : null, name: seat.name !== undefined ? seat.name : seat.index };
  }

  function drawSeats(ctx) {
    const seats = (state.model && state.model.seats) || [];
    const px = 1 / scale();
    seats.forEach((seat, i) => {
      const p = seatPose(seat);
      if (!p) return;
      ctx.fillStyle = "rgba(31, 95, 168, 0.85)";
      ctx.beginPath();
      ctx.arc(p.x, p.y, 10 * px, 0, 2 * Math.PI);
      ctx.fill();
      if ($("seat").value === String(i)) {   // the seat the answer is asked for
        ctx.strokeStyle = "#1f5fa8";
        ctx.lineWidth = 2 * px;
        ctx.beginPath();
        ctx.arc(p.x, p.y, 15 * px, 0, 2 * Math.PI);
        ctx.stroke();
      }
      if (p.yaw !== null) {   // the seat frame: +x into the table (red), +y to its left (green)
        ctx.lineWidth = 2.5 * px;
        for (const [angle, colour] of [[p.yaw, "#c0392b"], [p.yaw + Math.PI / 2, "#27ae60"]]) {
          ctx.strokeStyle = colour;
          ctx.beginPath();
          ctx.moveTo(p.x, p.y);
          ctx.lineTo(p.x + 0.1 * Math.cos(angle), p.y + 0.1 * Math.sin(angle));
          ctx.stroke();
        }
      }
      // Its number in the disc; its name and settings behind it (outside the table, where the person sits).
      pixelTransform(ctx);
      const [cx, cy] = worldToCanvas(p.x, p.y);
      ctx.font = "bold 10px system-ui, sans-serif";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillStyle = "#fff";
      ctx.fillText(String(i + 1), cx, cy);
      const back = p.yaw === null ? Math.PI / 2 : p.yaw + Math.PI;
      let [lx, ly] = worldToCanvas(p.x + 22 * px * Math.cos(back), p.y + 22 * px * Math.sin(back));
      if (Math.abs(lx - cx) > Math.abs(ly - cy)) [lx, ly] = [cx, cy + 20];   // sideways: below the disc instead
      const settings = seat.n_settings !== undefined ? ` (${seat.n_settings} settings)` : "";
      ctx.font = "11px system-ui, sans-serif";
      label(ctx, `seat ${i + 1}${p.name !== undefined ? `: ${p.name}` : ""}${settings}`, lx, ly);
      worldTransform(ctx);
    });
  }

  function drawArrow(ctx, x, y, yaw, length, px) {
    const ex = x + length * Math.cos(yaw), ey = y + length * Math.sin(yaw);
    ctx.beginPath();
    ctx.moveTo(x, y);
    ctx.lineTo(ex, ey);
    for (const side of [1, -1]) {
      const a = yaw + Math.PI + side * 0.45;
      ctx.moveTo(ex, ey);
      ctx.lineTo(ex + 5 * px * Math.cos(a), ey + 5 * px * Math.sin(a));
    }
    ctx.stroke();
  }

  function drawSamples(ctx) {
    const samples = state.lastSamples;
    if (!samples) return;
    const px = 1 / scale();
    ctx.strokeStyle = "rgba(10, 60, 140, 0.9)";
    ctx.lineWidth = 1.4 * px;
    for (const s of samples) drawArrow(ctx, s.x, s.y, s.yaw, ARROW_M, px);
  }

  function footprintOf(type) {
    const fp = state.model && state.model.footprints ? state.model.footprints[type] : null;
    if (fp && fp.length > 0 && fp.width > 0) return fp;
    return { shape: "rectangle", length: 0.08, width: 0.08, unknown: true };
  }

  function footprintPath(ctx, o) {
    const fp = footprintOf(o.object_type);
    ctx.beginPath();
    if (fp.shape === "disc") {
      ctx.arc(o.x, o.y, fp.length / 2, 0, 2 * Math.PI);
    } else {
      const c = Math.cos(o.yaw), s = Math.sin(o.yaw);
      const corners = [[1, 1], [-1, 1], [-1, -1], [1, -1]].map(([u, v]) => [
        o.x + (u * fp.length / 2) * c - (v * fp.width / 2) * s,
        o.y + (u * fp.length / 2) * s + (v * fp.width / 2) * c,
      ]);
      ctx.moveTo(corners[0][0], corners[0][1]);
      for (const p of corners.slice(1)) ctx.lineTo(p[0], p[1]);
      ctx.closePath();
    }
    return fp;
  }

  function drawPlaced(ctx) {
    const px = 1 / scale();
    for (const o of state.placed) {
      const fp = footprintPath(ctx, o);
      ctx.fillStyle = o === drag.object ? "rgba(255, 255, 255, 0.95)" : "rgba(250, 250, 250, 0.85)";
      ctx.fill();
      ctx.lineWidth = 1.5 * px;
      ctx.strokeStyle = "#333";
      ctx.setLineDash(fp.unknown ? [4 * px, 3 * px] : []);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.strokeStyle = "#b03a2e";
      drawArrow(ctx, o.x, o.y, o.yaw, Math.max(fp.length / 2, 0.04), px);
    }
    pixelTransform(ctx);
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    state.placed.forEach((o, i) => {
      const fp = footprintOf(o.object_type);
      const [x, y] = worldToCanvas(o.x, o.y);
      label(ctx, `${i + 1} ${o.object_type}`, x, y + Math.max(fp.length, fp.width) * scale() / 2 + 2);
    });
    worldTransform(ctx);
  }

  // The axes in the top-left corner, and the table's name.
  function drawFrame(ctx) {
    pixelTransform(ctx);
    const o = [PAD_PX + 6, PAD_PX + 6];
    const len = 34;
    ctx.lineWidth = 2;
    ctx.font = "bold 12px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    for (const [axis, colour, dx, dy] of [["x", "#c0392b", M.a, M.b], ["y", "#27ae60", M.c, M.d]]) {
      const n = Math.hypot(dx, dy);
      const ex = o[0] + len * dx / n, ey = o[1] + len * dy / n;
      ctx.strokeStyle = colour;
      ctx.fillStyle = colour;
      ctx.beginPath();
      ctx.moveTo(o[0], o[1]);
      ctx.lineTo(ex, ey);
      ctx.stroke();
      ctx.fillText(`+${axis}`, o[0] + (len + 10) * dx / n, o[1] + (len + 10) * dy / n);
    }
    const t = state.table;
    ctx.fillStyle = "#555";
    ctx.textAlign = "right";
    ctx.textBaseline = "alphabetic";
    ctx.font = "12px system-ui, sans-serif";
    const w = (t.x_max - t.x_min).toFixed(3), h = (t.y_max - t.y_min).toFixed(3);
    const canvas = $("canvas");
    ctx.fillText(`${t.name}: ${w} m (x) × ${h} m (y)`, canvas.clientWidth - PAD_PX, canvas.clientHeight - 8);
  }

  function drawLegend() {
    const stops = (r) => r.map((c, i) => `${rgb(c)} ${(100 * i) / (r.length - 1)}%`).join(", ");
    $("legend").innerHTML =
      `<div>component weight 0 → 1 (3σ ellipses; thick: the answer, solid: the requested type's learned ` +
      `components, dashed: other types')</div><div class="bar" style="background: linear-gradient(to right, ` +
      `${stops(WEIGHT_RAMP)})"></div><div>heat map: costmap value 10⁻³ → 1 (square-root scale); arrows: ` +
      `sampled poses</div><div class="bar" style="background: linear-gradient(to right, ${stops(HEAT_RAMP)})"></div>`;
  }

  // ---- the side panel --------------------------------------------------------------------------------------

  const DEG = 180 / Math.PI;

  function cell(text) {
    const td = document.createElement("td");
    td.textContent = text;
    return td;
  }

  function showAnswer() {
    const a = state.lastAnswer;
    $("answer").textContent = a ? JSON.stringify(a, null, 1) : "";
    $("request").textContent = state.lastRequest ? JSON.stringify(state.lastRequest, null, 1) : "";
    $("answer-type").textContent = a ? `${a.object_type}${a.requested_type && a.requested_type !== a.object_type ? ` (asked: ${a.requested_type})` : ""}` : "";
    $("answer-step").textContent = a ? a.step : "";
    $("model-version").textContent = a && a.model_version !== undefined ? `(model version ${a.model_version})` : "";
    const rel = $("relations");
    rel.replaceChildren(...(a ? a.relations : []).map((r) => {
      const li = document.createElement("li");
      li.textContent = `${r.base_type} #${r.base_component} → ${r.target_type} #${r.target_component}`;
      return li;
    }));
    if (a && !a.relations.length) rel.replaceChildren(Object.assign(document.createElement("li"), { textContent: "none" }));
    const ign = $("ignored");
    ign.replaceChildren(...(a ? a.ignored : []).map((i) => {
      const li = document.createElement("li");
      li.textContent = `${i.object_type} at (${i.x.toFixed(3)}, ${i.y.toFixed(3)}): ${i.reason}`;
      return li;
    }));
    if (a && !a.ignored.length) ign.replaceChildren(Object.assign(document.createElement("li"), { textContent: "none" }));
    const body = $("components").tBodies[0];
    body.replaceChildren(...(a ? a.components : []).map((c) => {
      const tr = document.createElement("tr");
      // Full-precision values for tests; String(number) is the shortest text that reads back exactly.
      Object.assign(tr.dataset, {
        index: String(c.index),
        meanX: String(c.mean[0]),
        meanY: String(c.mean[1]),
        covXx: String(c.covariance[0][0]),
        covXy: String(c.covariance[0][1]),
        covYx: String(c.covariance[1][0]),
        covYy: String(c.covariance[1][1]),
        weight: String(c.weight),
        yawMean: String(c.orientation.mean),
        yawVariance: String(c.orientation.variance),
      });
      tr.append(
        cell(String(c.index)), cell(c.mean[0].toFixed(3)), cell(c.mean[1].toFixed(3)), cell(c.weight.toFixed(3)),
        cell((c.orientation.mean * DEG).toFixed(0)), cell((Math.sqrt(c.orientation.variance) * DEG).toFixed(0)),
      );
      return tr;
    }));
  }

  function showPlaced() {
    const body = $("placed").tBodies[0];
    body.replaceChildren(...state.placed.map((o, i) => {
      const tr = document.createElement("tr");
      Object.assign(tr.dataset, { id: String(o.id), type: o.object_type, x: String(o.x), y: String(o.y), yaw: String(o.yaw) });
      tr.append(cell(String(i + 1)), cell(o.object_type), cell(o.x.toFixed(3)), cell(o.y.toFixed(3)), cell((o.yaw * DEG).toFixed(0)));
      return tr;
    }));
  }

  function setStatus(stateName, text) {
    const s = $("status");
    s.dataset.state = stateName;
    s.dataset.rev = String(state.shownRev);
    s.textContent = text;
  }

  // ---- asking the API ----------------------------------------------------------------------------------------

  function costmapBody() {
    const body = { object_type: $("requested").value, ...selectedGroup() };
    const method = methodParam();
    if (method) body.method = method;
    const seat = $("seat").value;
    if (seat !== "") body.seat = Number(seat);
    body.placed = state.placed.map((o) => ({ object_type: o.object_type, x: o.x, y: o.y }));
    return body;
  }

  // Something about the question changed: ask again. At most one round of requests is in flight; when it
  // returns and the question has changed meanwhile, the latest question is asked (drags stay responsive).
  function changed() {
    state.rev += 1;
    $("status").dataset.state = "busy";
    showPlaced();
    draw();
    pump();
  }

  async function pump() {
    if (state.inFlight) return;
    state.inFlight = true;
    try {
      while (state.shownRev !== state.rev) {
        const rev = state.rev;
        await ask(rev);
      }
    } finally {
      state.inFlight = false;
    }
  }

  async function ask(rev) {
    const body = costmapBody();
    const rasterBody = { ...body, resolution: Number($("resolution").value) };
    const n = Math.max(0, Math.floor(Number($("n-samples").value) || 0));
    const samplesBody = { ...body, n, seed: Math.max(0, Math.floor(Number($("seed").value) || 0)) };
    setStatus("busy", "asking…");
    try {
      const [answer, raster, samples] = await Promise.all([
        api("/api/costmap", body),
        api("/api/raster", rasterBody),
        n > 0 ? api("/api/samples", samplesBody) : Promise.resolve({ samples: [] }),
      ]);
      if (rev !== state.rev) return finish(rev);
      Object.assign(state, {
        lastRequest: body, lastAnswer: answer, lastRaster: raster, lastRasterRequest: rasterBody,
        lastSamples: samples.samples, lastError: "",
      });
      $("error").textContent = "";
      $("info").textContent = "";
      finish(rev, "answer");
    } catch (e) {
      if (rev !== state.rev) return finish(rev);
      const nowhere = e.status === 409;
      Object.assign(state, {
        lastRequest: body, lastAnswer: null, lastRaster: null, lastRasterRequest: rasterBody, lastSamples: null,
        lastError: e.message,
      });
      // "Nowhere" is an answer (every place learned for the type is taken, e.g. after "Set the table"),
      // shown as information; only a failed request is an error.
      $("error").textContent = nowhere ? "" : e.message;
      $("info").textContent = nowhere ? `nowhere left for ${body.object_type}: ${e.message}` : "";
      finish(rev, nowhere ? "nowhere" : "error");
    }
  }

  function finish(rev, outcome) {
    state.shownRev = rev;
    if (outcome === undefined) return;
    $("status").dataset.outcome = outcome;
    showAnswer();
    draw();
    const a = state.lastAnswer;
    const text = a
      ? `${a.object_type}: ${a.step} step, ${a.components.length} component(s), ${state.placed.length} placed`
      : outcome === "nowhere" ? "no free placement" : "the request failed";
    setStatus(rev === state.rev ? "ready" : "busy", text);
  }

  function busy() {
    $("status").dataset.state = "busy";
  }

  // Whether the page shows the answer to its current question (for tests: wait for this after an action).
  function settled() {
    return $("status").dataset.state === "ready" && state.shownRev === state.rev && !state.inFlight && state.loading === 0;
  }

  async function loadModel() {
    const params = { ...selectedGroup(), method: methodParam() };
    state.loading += 1;
    busy();
    try {
      state.model = await api(`/api/model${query(params)}`);
      fillSeats();
      if (state.model.table) {
        state.table = state.model.table;
        layout();
      }
    } catch (e) {
      state.model = null;
      fillSeats();
      $("error").textContent = `cannot load the model: ${e.message}`;
    } finally {
      state.loading -= 1;
    }
  }

  // The seat selector: "any", or one of the model's seats (an index into /api/model "seats").
  function fillSeats() {
    const select = $("seat");
    const old = select.value;
    const seats = (state.model && state.model.seats) || [];
    select.replaceChildren(new Option("any", ""), ...seats.map((seat, i) =>
      new Option(`${i + 1}${seat.name !== undefined ? `: ${seat.name}` : ""}`, String(i))));
    select.value = old !== "" && Number(old) < seats.length ? old : "";
    select.disabled = !seats.length;
  }

  async function groupChanged() {
    busy();
    stopDemo();
    fillGroupSelectors();
    fillTypeSelectors();
    await loadModel();
    changed();
  }

  // ---- the mouse -------------------------------------------------------------------------------------------

  const drag = { object: null, startPx: null, moved: false, offset: [0, 0] };

  function eventPx(ev) {
    const r = $("canvas").getBoundingClientRect();
    return [ev.clientX - r.left, ev.clientY - r.top];
  }

  function objectAt(x, y) {
    for (let i = state.placed.length - 1; i >= 0; i--) {
      const o = state.placed[i];
      const fp = footprintOf(o.object_type);
      const dx = x - o.x, dy = y - o.y;
      if (Math.hypot(dx, dy) <= GRAB_M) return o;
      if (fp.shape === "disc") {
        if (Math.hypot(dx, dy) <= fp.length / 2) return o;
      } else {
        const u = dx * Math.cos(o.yaw) + dy * Math.sin(o.yaw);
        const v = -dx * Math.sin(o.yaw) + dy * Math.cos(o.yaw);
        if (Math.abs(u) <= fp.length / 2 && Math.abs(v) <= fp.width / 2) return o;
      }
    }
    return null;
  }

  const mm = (v) => Math.round(v * 1000) / 1000;

  // The yaw a new object gets: the mean yaw of the learned component of its type nearest to it, else 0.
  function defaultYaw(type, x, y) {
    const item = state.model && state.model.items[type];
    if (!item || !item.components.length) return 0;
    let best = null, bestD = Infinity;
    for (const c of item.components) {
      const d = Math.hypot(c.mean[0] - x, c.mean[1] - y);
      if (d < bestD) { bestD = d; best = c; }
    }
    return best.orientation_mean;
  }

  function onDown(ev) {
    if (ev.button !== 0) return;
    stopDemo();
    const px = eventPx(ev);
    const [x, y] = canvasToWorld(px[0], px[1]);
    const o = objectAt(x, y);
    drag.startPx = px;
    drag.moved = false;
    drag.object = o;
    drag.offset = o ? [o.x - x, o.y - y] : [0, 0];
    $("canvas").setPointerCapture && ev.pointerId !== undefined && $("canvas").setPointerCapture(ev.pointerId);
    ev.preventDefault();
  }

  function onMove(ev) {
    const px = eventPx(ev);
    const [x, y] = canvasToWorld(px[0], px[1]);
    $("pointer").textContent = `pointer: x = ${x.toFixed(3)} m, y = ${y.toFixed(3)} m`;
    const canvas = $("canvas");
    if (!drag.startPx) {
      canvas.classList.toggle("over-object", objectAt(x, y) !== null);
      return;
    }
    if (!drag.moved && Math.hypot(px[0] - drag.startPx[0], px[1] - drag.startPx[1]) > DRAG_PX) drag.moved = true;
    if (drag.moved && drag.object) {
      canvas.classList.add("dragging");
      drag.object.x = mm(x + drag.offset[0]);
      drag.object.y = mm(y + drag.offset[1]);
      changed();
    }
  }

  function onUp(ev) {
    if (ev.button !== 0 || !drag.startPx) return;
    const px = eventPx(ev);
    const [x, y] = canvasToWorld(px[0], px[1]);
    if (!drag.object && !drag.moved) {
      const type = $("place-type").value;
      if (type) {
        const o = { id: state.nextId++, object_type: type, x: mm(x), y: mm(y), yaw: defaultYaw(type, x, y) };
        state.placed.push(o);
        changed();
      }
    } else if (drag.object && drag.moved) {
      drag.object.x = mm(x + drag.offset[0]);
      drag.object.y = mm(y + drag.offset[1]);
      changed();
    }
    drag.startPx = null;
    drag.object = null;
    $("canvas").classList.remove("dragging");
    draw();
  }

  function onContextMenu(ev) {
    ev.preventDefault();
    stopDemo();
    const px = eventPx(ev);
    const [x, y] = canvasToWorld(px[0], px[1]);
    const o = objectAt(x, y);
    if (!o) return;
    state.placed = state.placed.filter((p) => p !== o);
    changed();
  }

  function onWheel(ev) {
    const px = eventPx(ev);
    const [x, y] = canvasToWorld(px[0], px[1]);
    const o = objectAt(x, y);
    if (!o) return;
    ev.preventDefault();
    const step = (ev.deltaY > 0 ? -1 : 1) * Math.PI / 12;
    o.yaw = Math.atan2(Math.sin(o.yaw + step), Math.cos(o.yaw + step));
    showPlaced();
    draw();   // the yaw is drawn only: the API's placed objects are positions
  }

  // ---- "Set the table" -----------------------------------------------------------------------------------

  function stopDemo() {
    if (state.demo) {
      clearTimeout(state.demo.timer);
      $("demo-summary").textContent = `stopped after ${state.demo.next} of ${state.demo.steps.length} objects.`;
      state.demo = null;
      $("set-table").disabled = false;
    }
  }

  async function setTable() {
    stopDemo();
    const params = { ...selectedGroup(), method: methodParam(), seed: Math.max(0, Math.floor(Number($("seed").value) || 0)) };
    let demo;
    try {
      demo = await api(`/api/demo${query(params)}`);
    } catch (e) {
      $("error").textContent = `Set the table: ${e.message}`;
      return;
    }
    state.placed = [];
    const run = { steps: demo.steps, next: 0, timer: null };
    state.demo = run;
    $("set-table").disabled = true;
    $("demo").hidden = false;
    $("demo-steps").replaceChildren();
    $("demo-summary").textContent = `placing ${demo.steps.length} objects…`;
    changed();
    const placeNext = () => {
      if (state.demo !== run) return;
      if (run.next >= run.steps.length) {
        stopDemo();
        const why = (demo.stopped || []).map((s) => `${s.object_type}: ${s.reason}`).join("; ");
        $("demo-summary").textContent = `${demo.complete === false ? "The table is not complete" : "The table is complete"}: ` +
          `${demo.steps.length} objects placed.${why ? ` Stopped: ${why}.` : ""}`;
        return;
      }
      const s = run.steps[run.next++];
      state.placed.push({ id: state.nextId++, object_type: s.object_type, x: s.x, y: s.y, yaw: s.yaw });
      const li = document.createElement("li");
      li.textContent = `${s.object_type} at (${s.x.toFixed(3)}, ${s.y.toFixed(3)}), ${s.step !== undefined ? `${s.step} step` : ""}`;
      $("demo-steps").append(li);
      changed();
      run.timer = setTimeout(placeNext, state.demoDelay);
    };
    run.timer = setTimeout(placeNext, state.demoDelay);
  }

  // ---- "Quality" --------------------------------------------------------------------------------------------

  // The evaluation report is rendered generically: arrays of flat records become tables, scalars a list.
  function renderValue(value) {
    if (Array.isArray(value) && value.length && value.every((v) => v && typeof v === "object" && !Array.isArray(v))) {
      const keys = [...new Set(value.flatMap((v) => Object.keys(v)))];
      const table = document.createElement("table");
      const head = table.createTHead().insertRow();
      for (const k of keys) head.append(Object.assign(document.createElement("th"), { textContent: k }));
      const body = table.createTBody();
      for (const v of value) {
        const tr = body.insertRow();
        for (const k of keys) {
          const td = tr.insertCell();
          const x = v[k];
          if (x !== null && typeof x === "object") td.append(renderValue(x));
          else td.textContent = formatScalar(x);
          if (typeof x === "string") td.className = "text";
        }
      }
      return table;
    }
    if (value !== null && typeof value === "object") {
      const dl = document.createElement("dl");
      for (const [k, v] of Object.entries(value)) {
        dl.append(Object.assign(document.createElement("dt"), { textContent: k }));
        const dd = document.createElement("dd");
        if (v !== null && typeof v === "object") dd.append(renderValue(v));
        else if (typeof v === "string" && v.includes("\n")) dd.append(Object.assign(document.createElement("pre"), { textContent: v }));
        else dd.textContent = formatScalar(v);
        dl.append(dd);
      }
      return dl;
    }
    return document.createTextNode(formatScalar(value));
  }

  function formatScalar(x) {
    if (typeof x === "number") return Number.isInteger(x) ? String(x) : x.toPrecision(4);
    if (x === null || x === undefined) return "";
    return String(x);
  }

  // Nested records flattened to "a.b.c" -> scalar (lists of scalars joined).
  function flatten(value, prefix, out) {
    if (value !== null && typeof value === "object" && !Array.isArray(value)) {
      for (const [k, v] of Object.entries(value)) flatten(v, prefix ? `${prefix}.${k}` : k, out);
    } else if (Array.isArray(value) && value.some((v) => v !== null && typeof v === "object")) {
      value.forEach((v, i) => flatten(v, `${prefix}.${i}`, out));
    } else {
      out.set(prefix, Array.isArray(value) ? value.map(formatScalar).join(", ") : value);
    }
    return out;
  }

  // The evaluation report: its notes and settings, then one column per method, one row per measure.
  function renderReport(report) {
    const methods = Array.isArray(report.methods) ? report.methods : [];
    if (!methods.length || !methods.every((m) => m && typeof m === "object" && "method" in m)) return renderValue(report);
    const root = document.createElement("div");
    const settings = {};
    for (const [k, v] of Object.entries(report)) if (k !== "methods" && k !== "notes") settings[k] = v;
    root.append(renderValue(settings));
    if (Array.isArray(report.notes) && report.notes.length) {
      const ul = document.createElement("ul");
      for (const n of report.notes) ul.append(Object.assign(document.createElement("li"), { textContent: String(n) }));
      root.append(ul);
    }
    const flat = methods.map((m) => flatten(m, "", new Map()));
    const metrics = [...new Set(flat.flatMap((f) => [...f.keys()]))].filter((k) => k !== "method");
    const table = document.createElement("table");
    table.id = "quality-table";
    const head = table.createTHead().insertRow();
    head.append(Object.assign(document.createElement("th"), { textContent: "measure" }));
    for (const m of methods) head.append(Object.assign(document.createElement("th"), { textContent: m.method }));
    const body = table.createTBody();
    for (const metric of metrics) {
      const tr = body.insertRow();
      tr.append(Object.assign(document.createElement("th"), { textContent: metric }));
      methods.forEach((m, i) => {
        const td = tr.insertCell();
        const v = flat[i].get(metric);
        td.textContent = formatScalar(v);
        Object.assign(td.dataset, { method: String(m.method), metric, value: v === undefined ? "" : String(v) });
      });
    }
    root.append(table);
    return root;
  }

  async function showQuality() {
    const panel = $("quality-panel");
    const body = $("quality-body");
    panel.hidden = false;
    body.dataset.state = "busy";
    body.textContent = "evaluating (this runs once on the server and is then cached)…";
    try {
      const report = await api("/api/evaluate");
      body.replaceChildren(renderReport(report));
      body.dataset.state = "ready";
    } catch (e) {
      body.replaceChildren(Object.assign(document.createElement("p"), { className: "error", textContent: `The evaluation is not available: ${e.message}` }));
      body.dataset.state = "error";
    }
    panel.scrollIntoView({ behavior: "smooth", block: "nearest" });
  }

  // ---- start -----------------------------------------------------------------------------------------------

  async function start() {
    drawLegend();
    let groups;
    try {
      groups = await api("/api/groups");
    } catch (e) {
      $("error").textContent = `cannot load the groups: ${e.message}`;
      setStatus("error", "not connected");
      return;
    }
    state.groups = groups.groups;
    state.methods = groups.methods || [];
    state.table = groups.table;
    fillSelect($("method"), state.methods);
    $("method").disabled = !state.methods.length;
    fillGroupSelectors();
    fillTypeSelectors();
    layout();
    await loadModel();

    for (const level of LEVELS) $(level).addEventListener("change", groupChanged);
    $("method").addEventListener("change", async () => { await loadModel(); changed(); });
    for (const id of ["seat", "requested", "resolution", "n-samples", "seed"]) $(id).addEventListener("change", changed);
    $("all-types").addEventListener("change", draw);
    $("clear").addEventListener("click", () => { stopDemo(); state.placed = []; changed(); });
    $("set-table").addEventListener("click", setTable);
    $("quality").addEventListener("click", showQuality);
    $("quality-close").addEventListener("click", () => { $("quality-panel").hidden = true; });
    const canvas = $("canvas");
    canvas.addEventListener("pointerdown", onDown);
    canvas.addEventListener("pointermove", onMove);
    canvas.addEventListener("pointerup", onUp);
    canvas.addEventListener("contextmenu", onContextMenu);
    canvas.addEventListener("wheel", onWheel, { passive: false });
    window.addEventListener("resize", () => { layout(); draw(); });
    changed();
  }

  // For tests and the console: the state and the view transform (CSS pixels of the canvas <-> map metres).
  // Whether the map point (x, y) lies inside the footprint the page draws for placed object i: the same
  // path on the same canvas transform, asked with isPointInPath (nothing is drawn).
  function footprintContains(i, x, y) {
    const ctx = $("canvas").getContext("2d");
    const dpr = window.devicePixelRatio || 1;
    const [px, py] = worldToCanvas(x, y);
    ctx.save();
    worldTransform(ctx);
    footprintPath(ctx, state.placed[i]);
    ctx.restore();
    const inside = ctx.isPointInPath(px * dpr, py * dpr);
    ctx.beginPath();
    return inside;
  }

  window.viewer = { state, worldToCanvas, canvasToWorld, changed, settled, stopDemo, footprintContains };
  start();
})();
