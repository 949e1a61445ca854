// The field map: boundary, holes, obstacles and their safety zones, each drone's planned
// path (dashed where the pump is off, solid where it sprays), live vehicles with heading and a
// short trail, and the as-applied coverage image. Leaflet, lon/lat in and out.

import * as L from "leaflet";
import { GridLegend, MetricGrid } from "./grid.js";

/** One colour per drone index (colour-blind-friendly first, then more). */
export const PALETTE = [
  "#1f77b4", "#d62728", "#9467bd", "#ff7f0e", "#17becf",
  "#8c564b", "#e377c2", "#2ca02c", "#7f7f7f", "#bcbd22",
];
export const colourOf = (i) => PALETTE[((i % PALETTE.length) + PALETTE.length) % PALETTE.length];

const TRAIL_POINTS = 40; // ≈ 8 s of frames at 5 Hz
const R = 6378137.0;
const DEG = Math.PI / 180;

const ll = ([lon, lat]) => [lat, lon];

/** A ring [[lon, lat]] grown outward by `d` metres (mitred corners, capped at 2d). */
function offsetRing(ring, d) {
  const pts = ring.slice();
  if (pts.length > 1 && pts[0][0] === pts.at(-1)[0] && pts[0][1] === pts.at(-1)[1]) pts.pop();
  if (pts.length < 3) return ring;
  const [lon0, lat0] = pts[0];
  const kx = R * Math.cos(lat0 * DEG) * DEG;
  const ky = R * DEG;
  const xy = pts.map(([lon, lat]) => [(lon - lon0) * kx, (lat - lat0) * ky]);
  let s = 0; // shoelace: > 0 counter-clockwise
  xy.forEach((p, i) => {
    const q = xy[(i + 1) % xy.length];
    s += p[0] * q[1] - q[0] * p[1];
  });
  const out = s > 0 ? 1 : -1;
  const n = xy.length;
  const normal = (a, b) => {
    const dx = b[0] - a[0];
    const dy = b[1] - a[1];
    const len = Math.hypot(dx, dy) || 1;
    return [(out * dy) / len, (-out * dx) / len];
  };
  const res = xy.map((p, i) => {
    const n1 = normal(xy[(i - 1 + n) % n], p);
    const n2 = normal(p, xy[(i + 1) % n]);
    let bx = n1[0] + n2[0];
    let by = n1[1] + n2[1];
    const bl = Math.hypot(bx, by) || 1;
    bx /= bl;
    by /= bl;
    const cos = Math.max(0.5, bx * n1[0] + by * n1[1]);
    const m = d / cos;
    return [lon0 + (p[0] + bx * m) / kx, lat0 + (p[1] + by * m) / ky];
  });
  res.push(res[0]);
  return res;
}

function polygonsOf(geometry) {
  if (!geometry) return [];
  if (geometry.type === "Polygon") return [geometry.coordinates];
  if (geometry.type === "MultiPolygon") return geometry.coordinates;
  return [];
}

export class FieldMap {
  constructor(element, { onTileProblem } = {}) {
    this.map = L.map(element, {
      maxZoom: 22,
      minZoom: 2,
      zoomSnap: 0.25,
      attributionControl: false,
      preferCanvas: false,
    }).setView([20, 0], 3);
    this.grid = new MetricGrid({ maxZoom: 22, zIndex: 0 }).addTo(this.map);
    this.map.addControl(new GridLegend(this.grid));
    L.control.scale({ metric: true, imperial: false, position: "bottomright" }).addTo(this.map);

    // the as-applied image lies under the paths and markers (overlayPane is at z 400)
    this.map.createPane("coverage").style.zIndex = 350;
    this.fieldLayer = L.featureGroup().addTo(this.map);
    this.planLayer = L.featureGroup().addTo(this.map);
    this.coverageLayer = L.layerGroup().addTo(this.map);
    this.trailLayer = L.layerGroup().addTo(this.map);
    this.vehicleLayer = L.layerGroup().addTo(this.map);
    this.drawLayer = L.layerGroup().addTo(this.map);
    L.control
      .layers(
        null,
        {
          Field: this.fieldLayer,
          "Planned paths": this.planLayer,
          "As-applied coverage": this.coverageLayer,
          Trails: this.trailLayer,
          Vehicles: this.vehicleLayer,
        },
        { position: "topright", collapsed: true }
      )
      .addTo(this.map);

    // the container changes size with the layout (cards appear, the window turns): tell Leaflet
    new ResizeObserver(() => this.map.invalidateSize({ pan: false })).observe(element);

    this.tiles = null;
    this.onTileProblem = onTileProblem;
    this.vehicles = new Map(); // id → {marker, trail, points}
    this.coverage = null; // {overlay, url}
    this.hasView = false;
    this.draw = null;
  }

  /** Use a tile server (an {z}/{x}/{y} URL) over the grid; dropped again if it never answers. */
  setTiles(url) {
    if (this.tiles) this.tiles.remove();
    this.tiles = null;
    if (!url) return;
    let loaded = 0;
    let failed = 0;
    const layer = L.tileLayer(url, { maxNativeZoom: 19, maxZoom: 22, zIndex: 1 });
    layer.on("tileload", () => {
      loaded += 1;
    });
    layer.on("tileerror", () => {
      failed += 1;
      if (failed >= 6 && loaded === 0 && this.tiles === layer) {
        layer.remove();
        this.tiles = null;
        this.onTileProblem?.(url);
      }
    });
    this.tiles = layer.addTo(this.map);
  }

  // -- field ----------------------------------------------------------------------------------

  /** Draw a field (FieldOut) with its obstacles; `zones` = {clearance, rho0} in metres. */
  showField(field, zones = { clearance: 1.2, rho0: 2.0 }) {
    this.fieldLayer.clearLayers();
    if (!field) return;
    const polys = polygonsOf(field.geojson?.geometry);
    for (const rings of polys) {
      L.polygon(
        rings.map((r) => r.map(ll)),
        { color: "#2f6b1f", weight: 2.5, fillColor: "#7fbf5a", fillOpacity: 0.18, interactive: false }
      ).addTo(this.fieldLayer);
      for (const hole of rings.slice(1)) {
        L.polygon(hole.map(ll), {
          color: "#1d5fb4", weight: 2, dashArray: "6 4", fillColor: "#5b9bd5", fillOpacity: 0.35,
          className: "no-spray",
        })
          .bindTooltip("no-spray zone (hole)")
          .addTo(this.fieldLayer);
      }
    }
    for (const o of field.obstacles || []) this._obstacle(o.spec, zones);
    for (const e of field.geojson?.properties?.sensitive_edges || []) {
      L.polyline(e.line.map(ll), { color: "#6a1b9a", weight: 4, dashArray: "8 5",
        className: "sensitive-edge" }) // prettier-ignore
        .bindTooltip(`${e.name || "sensitive edge"}: no spray within ${e.buffer_m} m when downwind`)
        .addTo(this.fieldLayer);
    }
    const o = field.origin;
    this.grid.setReference(o.lat, o.lon);
  }

  _obstacle(spec, { clearance, rho0 }) {
    const label = `${spec.kind}${spec.height ? `, ${spec.height} m high` : ""}`;
    if (spec.center) {
      const c = ll(spec.center);
      L.circle(c, { radius: spec.radius + clearance + rho0, color: "#e08a00", weight: 1,
        dashArray: "2 4", fill: false, interactive: false }).addTo(this.fieldLayer); // prettier-ignore
      L.circle(c, { radius: spec.radius + clearance, color: "#c62828", weight: 2,
        dashArray: "6 4", fillColor: "#c62828", fillOpacity: 0.08, interactive: false,
        className: "safety-zone" }).addTo(this.fieldLayer); // prettier-ignore
      L.circle(c, { radius: spec.radius, color: "#4e342e", weight: 1.5, fillColor: "#6d4c41",
        fillOpacity: 0.8, className: "obstacle" }) // prettier-ignore
        .bindTooltip(`${label}, radius ${spec.radius} m`)
        .addTo(this.fieldLayer);
    } else if (spec.polygon) {
      const ring = spec.polygon;
      L.polygon(offsetRing(ring, clearance + rho0).map(ll), { color: "#e08a00", weight: 1,
        dashArray: "2 4", fill: false, interactive: false }).addTo(this.fieldLayer); // prettier-ignore
      L.polygon(offsetRing(ring, clearance).map(ll), { color: "#c62828", weight: 2,
        dashArray: "6 4", fillColor: "#c62828", fillOpacity: 0.08, interactive: false,
        className: "safety-zone" }).addTo(this.fieldLayer); // prettier-ignore
      L.polygon(ring.map(ll), { color: "#4e342e", weight: 1.5, fillColor: "#6d4c41",
        fillOpacity: 0.8, className: "obstacle" }) // prettier-ignore
        .bindTooltip(label)
        .addTo(this.fieldLayer);
    }
  }

  /** Fit the view to the field and the vehicles near it (their homes are often beside it). */
  fitField() {
    const field = this.fieldLayer.getBounds();
    if (!field.isValid()) return;
    const b = L.latLngBounds(field.getSouthWest(), field.getNorthEast());
    const centre = field.getCenter();
    for (const { marker } of this.vehicles.values()) {
      const p = marker.getLatLng();
      if (p.distanceTo(centre) < 500) b.extend(p);
    }
    this.map.fitBounds(b.pad(0.15), { maxZoom: 21, animate: false });
    this.hasView = true;
  }

  // -- plan -----------------------------------------------------------------------------------

  /** Each drone's path (dashed: pump off) and its spray parts (solid), in the drone's colour. */
  showPlan(plan) {
    this.planLayer.clearLayers();
    if (!plan) return;
    for (const d of plan.drones) {
      const colour = colourOf(d.index);
      const path = (d.path?.coordinates || []).map(ll);
      L.polyline(path, { color: colour, weight: 2, opacity: 0.75, dashArray: "5 6",
        className: `plan-path drone-${d.index}`, interactive: false }).addTo(this.planLayer); // prettier-ignore
      const parts = (d.spray?.coordinates || []).map((line) => line.map(ll));
      if (parts.length) {
        L.polyline(parts, { color: colour, weight: 5, opacity: 0.55, lineCap: "butt",
          className: `plan-spray drone-${d.index}` }) // prettier-ignore
          .bindTooltip(`drone ${d.index + 1} (${d.role}): spraying`)
          .addTo(this.planLayer);
      }
    }
  }

  // -- vehicles -------------------------------------------------------------------------------

  /** `list`: [{id, label, lat, lon, heading, colour, lost}]; vehicles not listed are removed. */
  updateVehicles(list) {
    const seen = new Set();
    let added = false;
    for (const v of list) {
      if (!Number.isFinite(v.lat) || !Number.isFinite(v.lon)) continue;
      seen.add(v.id);
      let entry = this.vehicles.get(v.id);
      if (!entry) {
        entry = this._addVehicle(v);
        added = true;
      }
      const pos = L.latLng(v.lat, v.lon);
      entry.marker.setLatLng(pos);
      const elt = entry.marker.getElement();
      if (elt) {
        elt.dataset.lat = v.lat.toFixed(7);
        elt.dataset.lon = v.lon.toFixed(7);
        elt.classList.toggle("lost", !!v.lost);
        elt.classList.toggle("armed", !!v.armed);
        elt.style.setProperty("--c", v.colour);
        const arrow = elt.querySelector(".veh-arrow");
        if (arrow && Number.isFinite(v.heading)) arrow.style.transform = `rotate(${v.heading}deg)`;
      }
      entry.trail.setStyle({ color: v.colour });
      const last = entry.points.at(-1);
      if (!last || last.distanceTo(pos) > 0.3) {
        entry.points.push(pos);
        if (entry.points.length > TRAIL_POINTS) entry.points.shift();
        entry.trail.setLatLngs(entry.points);
      }
    }
    for (const [id, entry] of this.vehicles) {
      if (!seen.has(id)) {
        entry.marker.remove();
        entry.trail.remove();
        this.vehicles.delete(id);
      }
    }
    if (added && this.fieldLayer.getBounds().isValid()) {
      this.fitField(); // newly heard vehicles near the field come into view
    } else if (!this.hasView && seen.size) {
      const b = L.latLngBounds(list.filter((v) => seen.has(v.id)).map((v) => [v.lat, v.lon]));
      this.map.fitBounds(b.pad(1.5), { maxZoom: 19, animate: false });
      this.hasView = true;
    }
  }

  _addVehicle(v) {
    const icon = L.divIcon({
      className: "veh-marker",
      iconSize: [30, 30],
      iconAnchor: [15, 15],
      html:
        '<svg class="veh-arrow" viewBox="-15 -15 30 30" aria-hidden="true">' +
        '<circle r="13" class="veh-halo"/><path d="M0,-11 L7.5,9 L0,4.5 L-7.5,9 Z"/></svg>' +
        `<span class="veh-label"></span>`,
    });
    const marker = L.marker([v.lat, v.lon], { icon, keyboard: false, title: v.label })
      .addTo(this.vehicleLayer);
    const elt = marker.getElement();
    elt.dataset.vehicle = v.id;
    elt.querySelector(".veh-label").textContent = v.short || v.label;
    const trail = L.polyline([], { color: v.colour, weight: 2.5, opacity: 0.9,
      className: "veh-trail", interactive: false }).addTo(this.trailLayer); // prettier-ignore
    const entry = { marker, trail, points: [] };
    this.vehicles.set(v.id, entry);
    return entry;
  }

  clearTrails() {
    for (const e of this.vehicles.values()) {
      e.points = [];
      e.trail.setLatLngs([]);
    }
  }

  // -- coverage -------------------------------------------------------------------------------

  /** Show the as-applied PNG (a Blob) over W,S,E,N bounds; the previous image is freed. */
  setCoverage(blob, { west, south, east, north }) {
    const url = URL.createObjectURL(blob);
    const bounds = [[south, west], [north, east]];
    const old = this.coverage?.url;
    if (!this.coverage) {
      const overlay = L.imageOverlay(url, bounds, { opacity: 0.6, className: "coverage-img",
        interactive: false, pane: "coverage" }); // prettier-ignore
      overlay.addTo(this.coverageLayer);
      this.coverage = { overlay, url };
    } else {
      this.coverage.overlay.setBounds(L.latLngBounds(bounds));
      this.coverage.overlay.setUrl(url);
      this.coverage.url = url;
    }
    if (old) setTimeout(() => URL.revokeObjectURL(old), 2000);
  }

  clearCoverage() {
    if (this.coverage) {
      this.coverage.overlay.remove();
      const url = this.coverage.url;
      setTimeout(() => URL.revokeObjectURL(url), 2000);
      this.coverage = null;
    }
  }

  // -- drawing --------------------------------------------------------------------------------

  /** Click corners; `onChange(n)` after each; resolves with the ring [[lon, lat]] or null. */
  drawPolygon(onChange) {
    this.cancelDrawing();
    const map = this.map;
    const pts = [];
    const vertices = [];
    const line = L.polyline([], { color: "#0b57d0", weight: 2, dashArray: "4 4" }).addTo(
      this.drawLayer
    );
    const shape = L.polygon([], { color: "#0b57d0", weight: 2, fillOpacity: 0.1 }).addTo(
      this.drawLayer
    );
    map.getContainer().classList.add("drawing");
    map.doubleClickZoom.disable();
    return new Promise((resolve) => {
      const redraw = () => {
        shape.setLatLngs(pts);
        onChange?.(pts.length);
      };
      const click = (e) => {
        if (pts.length >= 3 && map.latLngToContainerPoint(pts[0]).distanceTo(e.containerPoint) < 12) {
          done(true);
          return;
        }
        pts.push(e.latlng);
        vertices.push(
          L.circleMarker(e.latlng, { radius: 4, color: "#0b57d0", fillOpacity: 1 }).addTo(
            this.drawLayer
          )
        );
        redraw();
      };
      const move = (e) => {
        if (pts.length) line.setLatLngs([pts.at(-1), e.latlng, pts[0]]);
      };
      const key = (e) => {
        if (e.originalEvent.key === "Escape") done(false);
      };
      const done = (ok) => {
        map.off("click", click);
        map.off("mousemove", move);
        map.off("keydown", key);
        map.getContainer().classList.remove("drawing");
        map.doubleClickZoom.enable();
        this.drawLayer.clearLayers();
        this.draw = null;
        const ring = pts.map((p) => [p.lng, p.lat]);
        resolve(ok && ring.length >= 3 ? [...ring, ring[0]] : null);
      };
      map.on("click", click);
      map.on("mousemove", move);
      map.on("keydown", key);
      this.draw = {
        finish: () => done(true),
        cancel: () => done(false),
        undo: () => {
          pts.pop();
          vertices.pop()?.remove();
          if (!pts.length) line.setLatLngs([]);
          redraw();
        },
      };
    });
  }

  finishDrawing() {
    this.draw?.finish();
  }

  cancelDrawing() {
    this.draw?.cancel();
  }

  undoDrawing() {
    this.draw?.undo();
  }

  /** The next click on the map, as [lon, lat] (null if cancelled by Escape). */
  pickPoint() {
    const map = this.map;
    map.getContainer().classList.add("drawing");
    return new Promise((resolve) => {
      const click = (e) => finish([e.latlng.lng, e.latlng.lat]);
      const key = (e) => e.originalEvent.key === "Escape" && finish(null);
      const finish = (v) => {
        map.off("click", click);
        map.off("keydown", key);
        map.getContainer().classList.remove("drawing");
        resolve(v);
      };
      map.on("click", click);
      map.on("keydown", key);
    });
  }
}

