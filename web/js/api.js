// REST client of the GCS API (/api/v1) and the API key kept in sessionStorage.
//
// The key travels only as the X-API-Key header (and as the telemetry socket's first
// message): never in a URL, which would end up in access logs and the browser history.

const KEY_NAME = "gcs.apiKey";

export const apiKey = {
  get() {
    return sessionStorage.getItem(KEY_NAME) || "";
  },
  set(key) {
    sessionStorage.setItem(KEY_NAME, key);
  },
  clear() {
    sessionStorage.removeItem(KEY_NAME);
  },
};

/** A refused request: HTTP status, the service's detail text and where in the body. */
export class ApiError extends Error {
  constructor(status, detail, location) {
    super(ApiError.text(detail, location) || `HTTP ${status}`);
    this.status = status;
    this.detail = detail;
    this.location = location;
  }

  static text(detail, location) {
    if (Array.isArray(detail)) {
      return detail
        .map((d) => `${(d.loc || []).filter((p) => p !== "body").join(".")}: ${d.msg}`)
        .join("; ");
    }
    if (typeof detail === "string") {
      return location && !detail.includes(location) ? `${detail} (at ${location})` : detail;
    }
    return detail ? JSON.stringify(detail) : "";
  }
}

export class Api {
  constructor(base = new URL("api/v1/", document.baseURI)) {
    this.base = base;
  }

  url(path, query) {
    const u = new URL(path.replace(/^\//, ""), this.base);
    for (const [k, v] of Object.entries(query || {})) {
      if (v !== undefined && v !== null) u.searchParams.set(k, v);
    }
    return u;
  }

  /** fetch with the key; JSON in and out; a non-2xx answer throws ApiError. */
  async request(method, path, { json, body, query, contentType, raw = false } = {}) {
    const headers = { Accept: raw ? "*/*" : "application/json" };
    const key = apiKey.get();
    if (key) headers["X-API-Key"] = key;
    if (json !== undefined) {
      headers["Content-Type"] = "application/json";
      body = JSON.stringify(json);
    } else if (contentType) {
      headers["Content-Type"] = contentType;
    }
    let res;
    try {
      res = await fetch(this.url(path, query), { method, headers, body, cache: "no-store" });
    } catch (e) {
      throw new ApiError(0, `the service is unreachable (${e.message})`);
    }
    if (!res.ok) {
      let detail = res.statusText;
      let location = null;
      try {
        const doc = await res.json();
        detail = doc.detail ?? detail;
        location = doc.location ?? null;
      } catch {
        /* not JSON: keep the status text */
      }
      throw new ApiError(res.status, detail, location);
    }
    if (raw) return res;
    return res.status === 204 ? null : res.json();
  }

  get(path, query) {
    return this.request("GET", path, { query });
  }

  post(path, json, query) {
    return this.request("POST", path, { json, query });
  }

  // -- resources ------------------------------------------------------------------------------
  config() {
    return this.get("config");
  }
  vehicles() {
    return this.get("vehicles");
  }
  fields() {
    return this.get("fields", { limit: 100 });
  }
  field(id) {
    return this.get(`fields/${encodeURIComponent(id)}`);
  }
  createField(doc) {
    return this.post("fields", doc);
  }
  /** A KML/KMZ file as the raw body. */
  importKml(file, name) {
    const kmz = /\.kmz$/i.test(file.name);
    return this.request("POST", "fields/kml", {
      body: file,
      query: { name: name || undefined },
      contentType: kmz ? "application/vnd.google-earth.kmz" : "application/vnd.google-earth.kml+xml",
    });
  }
  addObstacle(fieldId, spec) {
    return this.post(`fields/${encodeURIComponent(fieldId)}/obstacles`, spec);
  }
  createPlan(fieldId, params) {
    return this.post("plans", { field_id: fieldId, params });
  }
  plan(id) {
    return this.get(`plans/${encodeURIComponent(id)}`);
  }
  missions() {
    return this.get("missions");
  }
  mission(id) {
    return this.get(`missions/${encodeURIComponent(id)}`);
  }
  createMission(planId, vehicleIds) {
    return this.post("missions", { plan_id: planId, vehicle_ids: vehicleIds });
  }
  /** start | pause | resume | abort */
  command(missionId, what) {
    return this.post(`missions/${encodeURIComponent(missionId)}/${what}`);
  }
  resumeVehicle(missionId, index) {
    return this.post(`missions/${encodeURIComponent(missionId)}/vehicles/${index}/resume`);
  }
  rtl(missionId, index) {
    return this.post(`missions/${encodeURIComponent(missionId)}/vehicles/${index}/rtl`);
  }
  events(missionId, after) {
    return this.get(`missions/${encodeURIComponent(missionId)}/events`, { after, limit: 500 });
  }
  report(missionId) {
    return this.get(`missions/${encodeURIComponent(missionId)}/report`);
  }
  /** The as-applied PNG and its lon/lat bounds from X-Bounds (W,S,E,N). */
  async coveragePng(missionId) {
    const res = await this.request("GET", `missions/${encodeURIComponent(missionId)}/coverage.png`, {
      raw: true,
    });
    const b = (res.headers.get("X-Bounds") || "").split(",").map(Number);
    if (b.length !== 4 || b.some((v) => !Number.isFinite(v))) {
      throw new ApiError(res.status, "coverage.png without a valid X-Bounds header");
    }
    return { blob: await res.blob(), bounds: { west: b[0], south: b[1], east: b[2], north: b[3] } };
  }
}
