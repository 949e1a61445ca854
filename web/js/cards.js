// Per-vehicle cards: mode, armed, altitude, speed, battery, tank, link and age of the last
// message, the vehicle's mission phase, an RTL button and a Resume button (after a refill at a
// breakpoint, or a lost vehicle heard again). A lost link is red: "LINK LOST n s".

import { el, num } from "./format.js";

/** Heard longer ago than this (or the service says not connected): the link is lost. */
export const LINK_LOST_S = 3.0;

/** A number and its unit (set smaller, so that the cards stay narrow); `prefix` before it. */
function value(node, v, digits, unit, prefix = "") {
  const n = num(v, digits);
  const text = n === "—" ? n : prefix + n;
  if (node.firstChild?.nodeValue === text && node.lastChild?.textContent === unit) return;
  node.replaceChildren(text, ...(n === "—" ? [] : [el("small", {}, unit)]));
}

/** The tank: a level the vehicle reports, or the service's estimate ("≈7.2 L est."), which a
 * vehicle without tank telemetry (PX4) has from the pump commanded since its last fill. */
function tank(node, s) {
  const est = s.tank_source === "estimated";
  value(node, s.tank_l, 1, est ? "L est." : "L", est ? "≈" : "");
  node.dataset.source = s.tank_source || "unknown";
  node.title = est
    ? "estimated from the pump commanded since the last fill (the vehicle reports no tank level)"
    : s.tank_source === "reported"
      ? "reported by the vehicle"
      : "unknown: the vehicle reports none and no fill was given";
}

export class VehicleCards {
  constructor(container, { onRtl, onResume } = {}) {
    this.container = container;
    this.onRtl = onRtl;
    this.onResume = onResume;
    this.cards = new Map(); // id → {root, fields}
  }

  _card(id) {
    let c = this.cards.get(id);
    if (c) return c;
    const f = {};
    const field = (name, label) =>
      el("div", { class: `vc-field vc-${name}` }, el("span", { class: "vc-k" }, label),
        (f[name] = el("span", { class: "vc-v" }, "—"))); // prettier-ignore
    f.rtl = el("button", { type: "button", class: "danger small vc-rtl", disabled: true }, "RTL");
    f.rtl.addEventListener("click", () => this.onRtl?.(id));
    f.resume = el("button", { type: "button", class: "small vc-resume", hidden: true }, "Resume");
    f.resume.addEventListener("click", () => this.onResume?.(id));
    const root = el(
      "article",
      { class: "vcard", dataset: { vehicle: id } },
      el("header", {},
        (f.swatch = el("span", { class: "swatch" })),
        (f.name = el("strong", { class: "vc-name" }, id)),
        (f.armed = el("span", { class: "vc-armed" }, "—"))), // prettier-ignore
      el("div", { class: "vc-state" },
        (f.phase = el("span", { class: "vc-phase" }, "idle")),
        (f.mode = el("span", { class: "vc-mode" }, "—"))), // prettier-ignore
      el("div", { class: "vc-grid" },
        field("alt", "alt"), field("speed", "speed"),
        field("battery", "batt"), field("tank", "tank")), // prettier-ignore
      el("footer", {},
        (f.link = el("div", { class: "vc-link", role: "status" }, "no link")), f.resume, f.rtl) // prettier-ignore
    );
    c = { root, f };
    this.cards.set(id, c);
    this.container.append(root);
    return c;
  }

  /**
   * Render every vehicle. `vehicles`: [{id, state, receivedAt}] with `state` a telemetry frame
   * entry (gcs.mission.service.state_dict); `ctx`: {colourOf(id), phaseOf(id), lostOf(id),
   * canRtl(id), resumeWhy(id) (why it can be resumed, or null), online} — online false while the telemetry socket is down (data is stale).
   */
  render(vehicles, ctx) {
    const now = performance.now();
    const seen = new Set();
    for (const { id, state: s, receivedAt } of vehicles) {
      seen.add(id);
      const { root, f } = this._card(id);
      const colour = ctx.colourOf(id);
      root.style.setProperty("--c", colour);
      f.mode.textContent = s.mode || "—";
      f.armed.textContent = s.armed ? "ARMED" : "disarmed";
      root.dataset.armed = s.armed ? "true" : "false";
      f.armed.classList.toggle("hot", !!s.armed);
      f.armed.title = s.in_air ? "in the air" : "on the ground";
      value(f.alt, s.alt_rel, 1, "m");
      value(f.speed, s.speed, 1, "m/s");
      value(f.battery, s.battery_pct, 0, "%");
      f.battery.classList.toggle("warn", Number.isFinite(s.battery_pct) && s.battery_pct < 25);
      tank(f.tank, s);
      const phase = ctx.phaseOf(id);
      f.phase.textContent = phase || (s.in_air ? "airborne" : "idle");
      root.dataset.phase = phase || "";
      f.rtl.disabled = !ctx.canRtl(id);
      const why = ctx.resumeWhy?.(id) ?? null;
      f.resume.hidden = !why;
      f.resume.title = why || "";

      const age =
        s.last_heard_s === null || s.last_heard_s === undefined
          ? null
          : s.last_heard_s + (now - receivedAt) / 1000;
      const lost = ctx.lostOf(id) || !s.connected || (age !== null && age > LINK_LOST_S);
      let text;
      let cls;
      if (age === null && !s.connected) {
        text = "NO LINK (never heard)";
        cls = "lost";
      } else if (lost) {
        text = `LINK LOST ${age === null ? "" : `${Math.round(age)} s`}`.trim();
        cls = "lost";
      } else if (!ctx.online) {
        text = `telemetry stale · ${num(age, 0, "s")}`;
        cls = "stale";
      } else {
        text = `link OK · ${num(age, 1, "s")}`;
        cls = "ok";
      }
      f.link.textContent = text;
      f.link.title = Number.isFinite(s.link_quality)
        ? `heartbeats: ${Math.round(100 * s.link_quality)} % of the last 5 s`
        : "";
      f.link.className = `vc-link ${cls}`;
      root.classList.toggle("lost", cls === "lost");
      root.dataset.link = cls;
    }
    for (const [id, c] of this.cards) {
      if (!seen.has(id)) {
        c.root.remove();
        this.cards.delete(id);
      }
    }
  }
}
