// The operator dashboard: wires the REST client, the telemetry socket, the map and the views.
//
// State lives here (one object); views render from it. Sources:
// - WebSocket frames (≤ 10 Hz): vehicle states → markers, trails, cards;
// - WebSocket events: a prompt to poll the mission and its events at once;
// - polling while a mission flies: the mission (1 s: state, phases), its events (2 s, with the
//   ?after= cursor), its report and coverage PNG (3 s: the live table and overlay).

import { Api, ApiError, apiKey } from "./api.js";
import { VehicleCards } from "./cards.js";
import { CoverageTable } from "./coverage.js";
import { confirmAction } from "./dialog.js";
import { EventLog } from "./eventlog.js";
import { area, duration, el, num, pct } from "./format.js";
import { colourOf, FieldMap } from "./map.js";
import { SocketState, TelemetrySocket } from "./socket.js";

const IN_FLIGHT = new Set(["preflight", "running", "paused"]);
const ENDED = new Set(["completed", "incomplete", "aborted", "failed", "interrupted"]);
// RTL stays available while returning: a vehicle its autopilot took over may only be holding
const NO_RTL_PHASES = new Set(["landed", "aborted", "failed", "planned"]);

const $ = (sel) => document.querySelector(sel);

const api = new Api();
const state = {
  config: null,
  order: [], // vehicle ids in the service's order
  vehicles: new Map(), // id → {state, receivedAt}
  fields: [],
  field: null,
  plan: null,
  mission: null,
  report: null,
  authed: false,
};

// -- views ------------------------------------------------------------------------------------

const fieldMap = new FieldMap($("#map"), {
  onTileProblem: (url) => note("info", `tile server ${url} unreachable: showing the metric grid`),
});
const cards = new VehicleCards($("#vehicle-cards"), {
  onRtl: (id) => rtlVehicle(id),
  onResume: (id) => resumeVehicle(id),
});
const coverage = new CoverageTable($("#coverage"));
const eventLog = new EventLog($("#event-log"));
const socket = new TelemetrySocket({ getKey: () => apiKey.get() });

coverage.render(null, null);

let toastTimer = null;
function toast(text, kind = "error") {
  const t = $("#toast");
  t.textContent = text;
  t.dataset.kind = kind;
  t.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => {
    t.hidden = true;
  }, 6000);
}

/** A line in the event log from the dashboard itself. */
function note(kind, text) {
  eventLog.add(kind, text);
}

function fail(what, e) {
  const text = `${what}: ${e instanceof ApiError ? e.message : String(e?.message || e)}`;
  toast(text);
  note("error", text);
  if (e instanceof ApiError && e.status === 401) {
    state.authed = false;
    renderAuth();
  }
}

/** Run an async UI action; errors end up in the toast and the log, never uncaught. */
function guard(what, fn) {
  return async (...args) => {
    try {
      await fn(...args);
    } catch (e) {
      fail(what, e);
    }
  };
}

function missionIndexOf(id) {
  return state.mission ? state.mission.vehicle_ids.indexOf(id) : -1;
}

function vehicleColour(id) {
  const k = missionIndexOf(id);
  return colourOf(k >= 0 ? k : Math.max(0, state.order.indexOf(id)));
}

function missionVehicle(id) {
  const k = missionIndexOf(id);
  return k >= 0 ? state.mission.vehicles.find((v) => v.index === k) : null;
}

const inFlight = () => !!state.mission && IN_FLIGHT.has(state.mission.state);

function renderVehicles() {
  const list = state.order
    .filter((id) => state.vehicles.has(id))
    .map((id) => ({ id, ...state.vehicles.get(id) }));
  if (!list.length) return;
  $("#vehicle-cards .empty")?.remove();
  cards.render(list, {
    colourOf: vehicleColour,
    phaseOf: (id) => missionVehicle(id)?.phase ?? null,
    lostOf: (id) => !!missionVehicle(id)?.lost,
    canRtl: (id) => {
      const v = missionVehicle(id);
      return inFlight() && !!v && !NO_RTL_PHASES.has(v.phase);
    },
    resumeWhy: (id) => resumeWhy(id),
    online: socket.state === SocketState.CONNECTED,
  });
}

function renderMarkers() {
  fieldMap.updateVehicles(
    state.order
      .filter((id) => state.vehicles.has(id))
      .map((id) => {
        const s = state.vehicles.get(id).state;
        const mv = missionVehicle(id);
        return {
          id,
          label: id,
          short: id.replace(/^drone/, ""),
          lat: s.lat,
          lon: s.lon,
          heading: s.heading_deg,
          armed: s.armed,
          colour: vehicleColour(id),
          lost: !s.connected || !!mv?.lost,
        };
      })
  );
}

function renderMission() {
  const m = state.mission;
  const badge = $("#mission-state");
  badge.textContent = m ? m.state : "no mission";
  badge.dataset.state = m ? m.state : "none";
  $("#mission-id").textContent = m ? m.id.slice(0, 8) : "";
  const s = m?.state;
  const canStart =
    !!state.plan && (!m || ENDED.has(s) || (s === "created" && m.plan_id === state.plan.id));
  $("#btn-start").disabled = !state.authed || !canStart;
  const working = m?.vehicles.some((v) => ["takeoff", "transit", "spraying"].includes(v.phase));
  $("#btn-pause").disabled = s !== "running" || !working;
  $("#btn-resume").disabled = !(s === "paused" || (s === "interrupted" && m && !m.flying));
  $("#btn-abort").disabled = !IN_FLIGHT.has(s);
  let text;
  if (!state.field) text = "Create or choose a field, plan it, then start.";
  else if (!state.plan) text = "Plan the field, then start.";
  else if (!m || s === "created") text = `Ready: ${state.plan.drones.length} drones will fly this plan.`;
  else if (IN_FLIGHT.has(s)) {
    const counts = new Map();
    for (const v of m.vehicles) counts.set(v.phase, (counts.get(v.phase) || 0) + 1);
    text = [...counts].map(([phase, n]) => `${n} ${phase}`).join(" · ") + ` (of ${m.vehicles.length})`;
  } else text = `Mission ${s}${m.ended_utc ? ` at ${new Date(m.ended_utc).toLocaleTimeString()}` : ""}.`;
  $("#mission-note").textContent = text;
  $("#btn-plan").disabled = !state.authed || !state.field || inFlight();
  $("#add-obstacle").disabled = !state.authed || !state.field || inFlight();
  $("#draw-field").disabled = !state.authed || inFlight();
  $("#field-file").disabled = !state.authed || inFlight();
  $("#field-select").disabled = !state.authed || inFlight();
}

function renderCoverage() {
  coverage.render(state.report, state.plan?.metrics ?? null);
}

function renderField() {
  const f = state.field;
  const zones = state.plan?.params?.apf ?? { clearance: 1.2, rho0: 2.0 };
  fieldMap.showField(f, zones);
  $("#field-info").textContent = f
    ? `${f.name}: ${area(f.area_m2)}, sprayable ${area(f.sprayable_area_m2)}, ` +
      `${f.obstacles.length} obstacle${f.obstacles.length === 1 ? "" : "s"}`
    : "No field.";
  const sel = $("#field-select");
  sel.replaceChildren(
    el("option", { value: "" }, "— none —"),
    ...state.fields.map((x) =>
      el("option", { value: x.id, selected: f && x.id === f.id }, `${x.name} (${area(x.area_m2)})`)
    )
  );
}

function renderPlan() {
  const p = state.plan;
  fieldMap.showPlan(p);
  if (!p) {
    $("#plan-info").textContent = "No plan.";
    return;
  }
  $("#plan-drones").value = p.drones.length;
  $("#plan-radius").value = p.params.spray_radius;
  $("#plan-speed").value = p.params.speed;
  $("#plan-height").value = p.params.spray_height;
  const m = p.metrics;
  $("#plan-info").textContent =
    `${p.drones.length} drones, ${m.lane_count} lanes, swath ${num(2 * p.params.spray_radius, 1, "m")}; ` +
    `predicted ${duration(m.predicted_operation_time_s)}, missed ${pct(m.predicted_missed_pct)}, ` +
    `over-sprayed ${pct(m.predicted_over_sprayed_pct)}; min separation ${num(m.min_separation_m, 1, "m")}` +
    (m.min_obstacle_clearance_m === null ? "" : `, obstacle clearance ${num(m.min_obstacle_clearance_m, 1, "m")}`);
}

function renderSocket() {
  const s = socket.state;
  const elt = $("#ws-status");
  elt.dataset.state = s;
  let text = {
    [SocketState.OFFLINE]: "telemetry offline",
    [SocketState.CONNECTING]: "telemetry connecting…",
    [SocketState.CONNECTED]: "telemetry connected",
    [SocketState.UNAUTHORISED]: apiKey.get() ? "telemetry: key refused" : "telemetry: enter the API key",
  }[s];
  if (s === SocketState.RECONNECTING) {
    const left = socket.retryAt ? Math.max(0, (socket.retryAt - Date.now()) / 1000) : 0;
    text = socket.retryAt ? `link to service lost · retry in ${left.toFixed(0)} s` : "reconnecting…";
  }
  elt.textContent = text;
}

function renderAuth() {
  const input = $("#api-key");
  const has = !!apiKey.get();
  input.placeholder = has ? "key stored" : "operator key";
  $("#key-form").dataset.state = state.authed ? "ok" : has ? "refused" : "missing";
  renderMission();
}

// -- data -------------------------------------------------------------------------------------

async function loadFields() {
  const res = await api.fields();
  state.fields = res.items;
  renderField();
}

async function selectField(field) {
  state.field = field;
  $("#field-name").value = "";
  if (state.plan && state.plan.field_id !== field?.id) state.plan = null;
  if (field && !state.fields.some((f) => f.id === field.id)) state.fields.unshift(field);
  renderField();
  renderPlan();
  fieldMap.fitField();
  renderMission();
}

async function showMission(m) {
  const changed = state.mission?.id !== m.id;
  state.mission = m;
  if (changed) {
    eventLog.follow(m.id);
    state.report = null;
    fieldMap.clearCoverage();
    if (state.plan?.id !== m.plan_id) {
      state.plan = await api.plan(m.plan_id);
      if (state.field?.id !== state.plan.field_id) state.field = await api.field(state.plan.field_id);
      renderField();
      renderPlan();
      fieldMap.fitField();
    }
  }
  renderMission();
  renderVehicles();
}

/** Pick up a mission already flying (a reload, another operator's tab). */
async function attachMission() {
  const list = await api.missions();
  const flying = list.filter((m) => IN_FLIGHT.has(m.state));
  const pick = (flying.length ? flying : list).sort((a, b) =>
    a.created_utc < b.created_utc ? 1 : -1
  )[0];
  if (pick) {
    await showMission(pick);
    await pollEvents();
    if (pick.state !== "created") await pollCoverage();
  }
}

async function boot() {
  const key = apiKey.get();
  if (!key) {
    state.authed = false;
    socket.start(); // no key: it waits, "enter the API key"
    renderAuth();
    renderSocket();
    return;
  }
  try {
    state.config = await api.config();
  } catch (e) {
    state.authed = false;
    renderAuth();
    fail("API key", e);
    return;
  }
  state.authed = true;
  renderAuth();
  fieldMap.setTiles(state.config.tile_url);
  socket.reconnectNow();
  await guard("fields", loadFields)();
  await guard("missions", attachMission)();
}

// -- polling ----------------------------------------------------------------------------------

const busy = new Set();
/** Run `fn` unless the same job is still running (slow network: no pile-up). */
async function once(name, fn) {
  if (busy.has(name)) return;
  busy.add(name);
  try {
    await fn();
  } finally {
    busy.delete(name);
  }
}

async function pollMission() {
  const m = state.mission;
  if (!m) return;
  const fresh = await api.mission(m.id);
  if (state.mission?.id !== fresh.id) return;
  const ended = IN_FLIGHT.has(m.state) && !IN_FLIGHT.has(fresh.state);
  await showMission(fresh);
  if (ended) {
    note("info", `mission ${fresh.state}`);
    await pollEvents();
    await pollCoverage();
  }
}

async function pollEvents() {
  await once("events", () => eventLog.poll(api));
}

async function pollCoverage() {
  const m = state.mission;
  // a mission not started has no coverage; one interrupted by a restart may have no report
  if (!m || m.state === "created" || m.state === "interrupted") return;
  await once("coverage", async () => {
    const [report, png] = await Promise.all([api.report(m.id), api.coveragePng(m.id)]);
    if (state.mission?.id !== m.id) return;
    state.report = report;
    fieldMap.setCoverage(png.blob, png.bounds);
    renderCoverage();
  });
}

let tick = 0;
const quiet = (what, fn) => async () => {
  try {
    await fn();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) fail(what, e);
    else if (tick % 10 === 0) note("error", `${what}: ${e.message}`);
  }
};
const pollMissionQuiet = quiet("mission", () => once("mission", pollMission));
const pollEventsQuiet = quiet("events", pollEvents);
const pollCoverageQuiet = quiet("coverage", pollCoverage);

setInterval(() => {
  tick += 1;
  if (!state.authed || !inFlight()) return;
  pollMissionQuiet();
  if (tick % 2 === 0) pollEventsQuiet();
  if (tick % 3 === 0) pollCoverageQuiet();
}, 1000);

setInterval(() => {
  renderVehicles();
  renderSocket();
}, 500);

let eventSoon = null;
function onServiceEvent(msg) {
  if (!state.mission || msg.mission !== state.mission.id) return;
  clearTimeout(eventSoon);
  eventSoon = setTimeout(() => {
    pollMissionQuiet();
    pollEventsQuiet();
  }, 150);
}

// -- telemetry --------------------------------------------------------------------------------

let frameQueued = false;
function takeVehicles(list) {
  const now = performance.now();
  for (const s of list) {
    if (!state.order.includes(s.id)) state.order.push(s.id);
    state.vehicles.set(s.id, { state: s, receivedAt: now });
  }
  if (!frameQueued) {
    frameQueued = true;
    requestAnimationFrame(() => {
      frameQueued = false;
      renderMarkers();
      renderVehicles();
    });
  }
}

socket.addEventListener("message", (ev) => {
  const msg = ev.detail;
  if (msg.type === "hello") {
    state.order = msg.vehicles.map((v) => v.id);
    takeVehicles(msg.vehicles);
  } else if (msg.type === "telemetry") {
    takeVehicles(msg.vehicles);
  } else if (msg.type === "event") {
    onServiceEvent(msg);
  }
});
socket.addEventListener("status", (ev) => {
  renderSocket();
  if (ev.detail.state === SocketState.CONNECTED && socket.connects > 1) {
    note("info", "telemetry reconnected");
    if (inFlight()) {
      pollMissionQuiet();
      pollEventsQuiet();
    }
  }
});
socket.addEventListener("refused", (ev) => {
  note("error", `telemetry refused: ${ev.detail.reason || "API key"}`);
});
window.addEventListener("online", () => socket.reconnectNow());

// -- field controls ---------------------------------------------------------------------------

function withName(doc) {
  const name = $("#field-name").value.trim();
  if (!name || typeof doc !== "object" || doc === null) return doc;
  if (doc.type === "Feature") return { ...doc, properties: { ...(doc.properties || {}), name } };
  if (doc.type === "Polygon" || doc.type === "MultiPolygon") {
    return { type: "Feature", geometry: doc, properties: { name } };
  }
  if (doc.type === "FeatureCollection" && doc.features?.length === 1) {
    const f = doc.features[0];
    return { ...doc, features: [{ ...f, properties: { ...(f.properties || {}), name } }] };
  }
  return doc.geometry || doc.local ? { ...doc, name } : doc;
}

$("#field-file").addEventListener(
  "change",
  guard("field upload", async (ev) => {
    const input = ev.target;
    const file = input.files?.[0];
    if (!file) return;
    try {
      let field;
      if (/\.km[lz]$/i.test(file.name)) {
        field = await api.importKml(file, $("#field-name").value.trim());
      } else {
        let doc;
        try {
          doc = JSON.parse(await file.text());
        } catch (e) {
          throw new Error(`${file.name} is not JSON (${e.message})`);
        }
        field = await api.createField(withName(doc));
      }
      note("operator", `field ${field.name} created from ${file.name}`);
      await selectField(field);
    } finally {
      input.value = "";
    }
  })
);

$("#field-select").addEventListener(
  "change",
  guard("field", async (ev) => {
    const id = ev.target.value;
    await selectField(id ? await api.field(id) : null);
  })
);

$("#draw-field").addEventListener(
  "click",
  guard("draw field", async () => {
    const bar = $("#draw-bar");
    bar.hidden = false;
    $(".map-area").scrollIntoView({ block: "start", behavior: "instant" });
    const hint = (n) => {
      $("#draw-hint").textContent =
        `Click the map to add corners (${n} so far); click the first corner or Finish to close.`;
    };
    hint(0);
    let ring;
    try {
      ring = await fieldMap.drawPolygon(hint);
    } finally {
      bar.hidden = true;
    }
    if (!ring) return;
    const name = $("#field-name").value.trim() || `field ${new Date().toLocaleString()}`;
    const field = await api.createField({
      type: "Feature",
      properties: { name },
      geometry: { type: "Polygon", coordinates: [ring] },
    });
    note("operator", `field ${field.name} drawn (${area(field.area_m2)})`);
    await selectField(field);
  })
);
$("#draw-finish").addEventListener("click", () => fieldMap.finishDrawing());
$("#draw-undo").addEventListener("click", () => fieldMap.undoDrawing());
$("#draw-cancel").addEventListener("click", () => fieldMap.cancelDrawing());

$("#add-obstacle").addEventListener(
  "click",
  guard("obstacle", async () => {
    if (!state.field) return;
    const radius = Number($("#obstacle-radius").value);
    toast("Click the map where the tree stands (Esc: cancel)", "info");
    $(".map-area").scrollIntoView({ block: "start", behavior: "instant" });
    const at = await fieldMap.pickPoint();
    $("#toast").hidden = true;
    if (!at) return;
    await api.addObstacle(state.field.id, { kind: "tree", center: at, radius, height: 8 });
    note("operator", `tree of radius ${radius} m added`);
    state.plan = null;
    await selectField(await api.field(state.field.id));
  })
);

// -- plan and mission controls ----------------------------------------------------------------

$("#plan-form").addEventListener(
  "submit",
  guard("plan", async (ev) => {
    ev.preventDefault();
    if (!state.field) return;
    const params = {
      drones: Number($("#plan-drones").value),
      spray_radius: Number($("#plan-radius").value),
      speed: Number($("#plan-speed").value),
      spray_height: Number($("#plan-height").value),
    };
    // the vehicles' tank: sorties are planned within it, and a vehicle that reports no tank
    // level (PX4) is taken to start full of it unless a fill is given
    const tank = $("#plan-tank").value.trim();
    if (tank !== "") params.tank_capacity_l = Number(tank);
    $("#btn-plan").disabled = true;
    $("#plan-info").textContent = "Planning…";
    try {
      state.plan = await api.createPlan(state.field.id, params);
    } finally {
      renderMission();
    }
    if (state.mission && !IN_FLIGHT.has(state.mission.state)) {
      state.mission = null;
      state.report = null;
      fieldMap.clearCoverage();
    }
    note("operator", `plan ${state.plan.id.slice(0, 8)}: ${state.plan.drones.length} drones`);
    renderField();
    renderPlan();
    renderCoverage();
    renderMission();
  })
);

$("#btn-start").addEventListener(
  "click",
  guard("start", async () => {
    const plan = state.plan;
    if (!plan) return;
    $("#btn-start").disabled = true;
    try {
      let m = state.mission;
      if (!m || m.state !== "created" || m.plan_id !== plan.id) {
        const free = (await api.vehicles()).filter((v) => v.connected && !v.mission).map((v) => v.id);
        const n = plan.drones.length;
        if (free.length < n) {
          throw new Error(`the plan needs ${n} vehicles; ${free.length} connected and free`);
        }
        m = await api.createMission(plan.id, free.slice(0, n));
        note("operator", `mission ${m.id.slice(0, 8)} created for ${m.vehicle_ids.join(", ")}`);
        await showMission(m);
      }
      fieldMap.clearTrails();
      const started = await api.command(m.id, "start");
      note("operator", "start sent");
      await showMission(started);
      await pollEvents();
    } finally {
      renderMission();
    }
  })
);

async function simple(what) {
  const m = state.mission;
  if (!m) return;
  await showMission(await api.command(m.id, what));
  note("operator", `${what} sent`);
}
$("#btn-pause").addEventListener("click", guard("pause", () => simple("pause")));
$("#btn-resume").addEventListener("click", guard("resume", () => simple("resume")));

$("#btn-abort").addEventListener(
  "click",
  guard("abort", async () => {
    const m = state.mission;
    if (!m) return;
    const ok = await confirmAction($("#confirm-dialog"), {
      title: "Abort the mission?",
      text: `All ${m.vehicle_ids.length} drones stop spraying and return home (RTL). This cannot be undone; the rest of the field stays unsprayed.`,
      confirm: "Abort: all drones home",
    });
    if (!ok) return;
    await simple("abort");
  })
);

/** Why vehicle `id` can be resumed now (its open breakpoint, or lost), or null. */
function resumeWhy(id) {
  const m = state.mission;
  const v = missionVehicle(id);
  if (!inFlight() || !v) return null;
  if (v.lost) return "lost: resume it once it is heard again";
  const k = missionIndexOf(id);
  const bp = (m.breakpoints || []).find((b) => b.vehicle === k);
  if (v.phase === "landed" && bp && bp.remaining && bp.reason !== "progress") {
    return `landed at its breakpoint (${bp.reason}): refill, then resume from it`;
  }
  return null;
}

async function resumeVehicle(id) {
  const m = state.mission;
  const k = missionIndexOf(id);
  const why = resumeWhy(id);
  if (!m || k < 0 || !why) return;
  const ok = await confirmAction($("#confirm-dialog"), {
    title: `Resume ${id}?`,
    text: `${id} is ${why}. It takes off and flies the rest of its share.`,
    confirm: `Resume ${id}`,
  });
  if (!ok) return;
  try {
    await showMission(await api.resumeVehicle(m.id, k));
    note("operator", `resume ${id} sent`);
  } catch (e) {
    fail(`resume ${id}`, e);
  }
}

async function rtlVehicle(id) {
  const m = state.mission;
  const k = missionIndexOf(id);
  if (!m || k < 0) return;
  const ok = await confirmAction($("#confirm-dialog"), {
    title: `Send ${id} home?`,
    text: `${id} stops spraying and returns to launch (RTL). Its remaining lanes are kept for a resume; the others fly on.`,
    confirm: `RTL ${id}`,
  });
  if (!ok) return;
  try {
    await showMission(await api.rtl(m.id, k));
    note("operator", `RTL ${id} sent`);
  } catch (e) {
    fail(`RTL ${id}`, e);
  }
}

// -- API key ----------------------------------------------------------------------------------

$("#key-form").addEventListener(
  "submit",
  guard("API key", async (ev) => {
    ev.preventDefault();
    const input = $("#api-key");
    const key = input.value.trim();
    if (!key) return;
    apiKey.set(key);
    input.value = "";
    await boot();
  })
);
$("#key-forget").addEventListener("click", () => {
  apiKey.clear();
  state.authed = false;
  socket.stop();
  renderAuth();
  renderSocket();
});


renderField();
renderPlan();
renderMission();
renderSocket();
boot();
