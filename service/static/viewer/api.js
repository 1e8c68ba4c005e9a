// The visplan HTTP API as the viewer uses it: JSON calls, binary downloads and the plan's
// server-sent events, all with fetch() so that the API key (when the server has keys on)
// goes in the Authorization header; EventSource cannot send headers.

const KEY_STORAGE = "visplan.apiKey";  // sessionStorage only: the key lives with the tab

export class ApiError extends Error {
  constructor(status, detail, problem) {
    super(detail);
    this.status = status;
    this.problem = problem;
  }
}

export class Api {
  constructor(root) {
    this.root = root;            // the server's root path ("" unless behind a prefix)
    this.key = sessionStorage.getItem(KEY_STORAGE);
  }

  setKey(key) {
    this.key = key || null;
    if (this.key) sessionStorage.setItem(KEY_STORAGE, this.key);
    else sessionStorage.removeItem(KEY_STORAGE);
  }

  url(path) { return this.root + path; }

  headers(extra = {}) {
    return this.key ? { ...extra, Authorization: `Bearer ${this.key}` } : { ...extra };
  }

  async fetch(path, options = {}) {
    const r = await fetch(this.url(path), { ...options, headers: this.headers(options.headers) });
    if (!r.ok) {
      let problem = null;
      try { problem = await r.json(); } catch (e) { /* not JSON */ }
      const detail = problem?.detail || problem?.title || `${r.status} ${r.statusText}`;
      throw new ApiError(r.status, `${options.method || "GET"} ${path}: ${detail}`, problem);
    }
    return r;
  }

  async json(path, options = {}) {
    const r = await this.fetch(path, options);
    return r.status === 204 ? null : r.json();
  }

  post(path, body, headers = {}) {
    return this.json(path, { method: "POST", body: JSON.stringify(body),
      headers: { "Content-Type": "application/json", ...headers } });
  }

  async arrayBuffer(path) { return (await this.fetch(path)).arrayBuffer(); }
  async blob(path) { return (await this.fetch(path)).blob(); }

  // Does the server want a key, and is ours refused? Without a key the OpenAPI document
  // says (operations declare Bearer security only when the server has keys on), so no call
  // is made just to be refused; with one, a cheap /v1 call checks it.
  async needsKey() {
    if (!this.key) {
      const r = await fetch(this.url("/openapi.json"));
      if (!r.ok) throw new ApiError(r.status, `GET /openapi.json: ${r.status} ${r.statusText}`);
      const spec = await r.json();
      return !!(spec.paths?.["/v1/robots"]?.get?.security || []).length;
    }
    const r = await fetch(this.url("/v1/robots"), { headers: this.headers() });
    if (r.status === 401) return true;
    if (!r.ok) throw new ApiError(r.status, `GET /v1/robots: ${r.status} ${r.statusText}`);
    return false;
  }

  uploadPart(file, units) {
    const q = new URLSearchParams({ filename: file.name });
    if (units) q.set("units", units);
    return this.json(`/v1/parts?${q}`, { method: "POST", body: file,
      headers: { "Content-Type": "application/octet-stream" } });
  }

  async allFaces(partId) {
    const faces = [];
    let cursor = null;
    do {
      const q = new URLSearchParams({ limit: "500" });
      if (cursor) q.set("cursor", cursor);
      const page = await this.json(`/v1/parts/${partId}/faces?${q}`);
      faces.push(...page.items);
      cursor = page.next_cursor;
    } while (cursor);
    return faces;
  }

  // Follow GET /v1/plans/{id}/events until its final event, calling onEvent(data) for each
  // status event. Reconnects (after the server's retry delay) if the stream breaks before
  // the final event. Resolves with the final event's data.
  async followPlan(planId, onEvent, signal) {
    let retryMs = 2000;
    let lastId = null;
    for (let attempt = 0; ; attempt++) {
      let response;
      try {
        const headers = this.headers({ Accept: "text/event-stream" });
        if (lastId) headers["Last-Event-ID"] = lastId;
        response = await fetch(this.url(`/v1/plans/${planId}/events`), { headers, signal });
      } catch (e) {
        if (signal?.aborted || attempt >= 5) throw e;
        await new Promise((r) => setTimeout(r, retryMs));
        continue;
      }
      if (!response.ok) {
        let problem = null;
        try { problem = await response.json(); } catch (e) { /* not JSON */ }
        throw new ApiError(response.status, `events of ${planId}: ${problem?.detail ||
          response.status}`, problem);
      }
      const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
      let buffer = "";
      let final = null;
      try {
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buffer += value.replace(/\r\n?/g, "\n");
          let cut;
          while ((cut = buffer.indexOf("\n\n")) >= 0) {
            const block = buffer.slice(0, cut);
            buffer = buffer.slice(cut + 2);
            const ev = { event: "message", data: [], id: null };
            for (const line of block.split("\n")) {
              if (!line || line.startsWith(":")) continue;
              const colon = line.indexOf(":");
              const field = colon < 0 ? line : line.slice(0, colon);
              const val = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
              if (field === "data") ev.data.push(val);
              else if (field === "event") ev.event = val;
              else if (field === "id") ev.id = val;
              else if (field === "retry" && /^\d+$/.test(val)) retryMs = Number(val);
            }
            if (ev.id !== null) lastId = ev.id;
            if (ev.event !== "status" || !ev.data.length) continue;
            const data = JSON.parse(ev.data.join("\n"));
            onEvent(data);
            if (data.final) final = data;
          }
        }
      } catch (e) {
        if (signal?.aborted) throw e;
      }
      if (final) return final;
      if (attempt >= 5) throw new Error(`the event stream of ${planId} kept breaking`);
      await new Promise((r) => setTimeout(r, retryMs));
    }
  }
}
