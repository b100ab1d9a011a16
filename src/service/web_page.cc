// The web page served at / — one self-contained file: no script, style, font
// or image is loaded from anywhere else, so it works offline. It speaks to the
// same /v1 endpoints a program uses (with the key typed into the page, kept in
// the browser's localStorage and sent as Authorization: Bearer).
#include "service/http_server.h"

namespace episodic::service {

namespace {
const char* kPage = R"HTML(<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>episodic memory</title>
<link rel="icon" href="data:,">
<style>
  :root { --bg: #f6f7f9; --fg: #1d232b; --muted: #5d6773; --line: #d8dde3; --accent: #2f6fde; --card: #fff; }
  * { box-sizing: border-box; }
  body { margin: 0; font: 14px/1.4 system-ui, sans-serif; background: var(--bg); color: var(--fg); }
  header { display: flex; gap: 16px; align-items: center; padding: 10px 18px; background: #1d232b; color: #fff; }
  header h1 { font-size: 18px; margin: 0; }
  header .summary { color: #c9d1db; flex: 1; }
  header input { width: 14em; }
  main { display: grid; grid-template-columns: minmax(360px, 1fr) minmax(360px, 1fr); gap: 16px; padding: 16px; }
  section { background: var(--card); border: 1px solid var(--line); border-radius: 8px; padding: 12px 14px; min-width: 0; }
  section.wide { grid-column: 1 / -1; }
  h2 { font-size: 15px; margin: 0 0 8px; }
  .drop { border: 2px dashed var(--line); border-radius: 8px; padding: 18px; text-align: center; color: var(--muted); }
  .drop.over { border-color: var(--accent); background: #eef3fd; }
  .button { display: inline-block; border: 1px solid var(--accent); color: var(--accent); border-radius: 4px; padding: 2px 8px; cursor: pointer; background: #fff; }
  button { font: inherit; }
  .options { display: flex; flex-wrap: wrap; gap: 8px 14px; margin: 8px 0; color: var(--muted); align-items: center; }
  .options input[type=number] { width: 4.5em; }
  .options input[type=text] { width: 9em; }
  .status { color: var(--muted); min-height: 1.4em; margin: 6px 0; }
  .status.error { color: #b3261e; }
  .cards { display: flex; flex-wrap: wrap; gap: 10px; }
  .card { border: 1px solid var(--line); border-radius: 6px; padding: 6px; background: #fff; cursor: pointer; width: 248px; }
  .card:hover { border-color: var(--accent); }
  .card .title { font-weight: 600; white-space: nowrap; overflow: hidden; text-overflow: ellipsis; }
  .card .meta { color: var(--muted); font-size: 12px; white-space: nowrap; overflow: hidden; text-overflow: ellipsis; }
  .card .score { font-variant-numeric: tabular-nums; color: var(--accent); font-weight: 600; }
  .frames { display: flex; gap: 3px; margin-top: 4px; }
  .frames img { width: 76px; height: 76px; object-fit: cover; border-radius: 3px; background: #e9ecef; image-rendering: pixelated; }
  .query { display: flex; gap: 10px; align-items: center; margin: 6px 0; }
  .query img, .query video { max-height: 96px; border-radius: 4px; image-rendering: pixelated; }
  .panes { display: flex; flex-wrap: wrap; gap: 14px; }
  .pane h3 { font-size: 13px; margin: 4px 0; color: var(--muted); font-weight: 600; }
  .pane video, .pane img.big { width: 192px; height: 192px; background: #e9ecef; border-radius: 4px; image-rendering: pixelated; }
  .pane img.strip { height: 64px; image-rendering: pixelated; display: block; margin-top: 4px; }
  #act-picture { max-width: 100%; border-radius: 4px; display: block; margin-top: 8px; }
  pre { background: #f1f3f5; padding: 6px; border-radius: 4px; white-space: pre-wrap; font-size: 12px; }
  .pager { display: flex; gap: 10px; align-items: center; margin: 8px 0; }
  [hidden] { display: none !important; }
</style>
</head>
<body>
<header>
  <h1>episodic memory</h1>
  <span class="summary" id="summary">loading…</span>
  <label>key <input id="key" type="password" autocomplete="off" placeholder="when the server needs one"></label>
</header>
<main>
  <section id="recall-section">
    <h2>Recall</h2>
    <div class="drop" id="recall-drop">Drop a clip, a frames archive or a picture here, or
      <label class="button">choose a file<input type="file" id="recall-file" hidden></label></div>
    <div class="options">
      <label>top <input id="recall-top" type="number" value="5" min="1" max="100"></label>
      <label>metric <select id="recall-metric"><option>cosine</option><option>euclidean</option></select></label>
      <label>pca <input id="recall-pca" type="text" value="none" title="none, K or class-mean:K"></label>
      <label>label <input id="recall-label" type="text" placeholder="any"></label>
      <label><input id="recall-group" type="checkbox"> one per source</label>
    </div>
    <div class="query" id="recall-query"></div>
    <div class="status" id="recall-status"></div>
    <div class="cards" id="matches"></div>
  </section>

  <section id="act-section">
    <h2>Act: the recalled motion drawn on a scene</h2>
    <div class="drop" id="act-drop">Drop a scene picture here, or
      <label class="button">choose a picture<input type="file" id="act-file" accept="image/*" hidden></label></div>
    <div class="status" id="act-status"></div>
    <img id="act-picture" alt="" hidden>
    <pre id="act-summary" hidden></pre>
  </section>

  <section id="episode-section" class="wide" hidden>
    <h2 id="episode-title">Episode</h2>
    <div class="meta" id="episode-meta"></div>
    <div class="panes">
      <div class="pane"><h3>key frames</h3><div class="frames" id="episode-frames"></div></div>
      <div class="pane"><h3>reconstruction</h3><video id="episode-recon" muted loop autoplay playsinline></video>
        <img class="strip" id="episode-recon-strip" alt=""></div>
      <div class="pane"><h3>prediction (the frames after)</h3><video id="episode-pred" muted loop autoplay playsinline></video>
        <img class="strip" id="episode-pred-strip" alt=""></div>
    </div>
    <div class="status" id="episode-status"></div>
    <button id="episode-close">close</button>
  </section>

  <section id="browse-section" class="wide">
    <h2>Browse</h2>
    <div class="options">
      <label>label <input id="browse-label" type="text" placeholder="any"></label>
      <label>source starts with <input id="browse-source" type="text"></label>
      <label>memorised since <input id="browse-since" type="text" placeholder="2026-12-01"></label>
      <button id="browse-apply">filter</button>
    </div>
    <div class="pager"><button id="browse-prev">‹ previous</button><span id="browse-info"></span><button id="browse-next">next ›</button></div>
    <div class="cards" id="episodes"></div>
  </section>
</main>
<script>
"use strict";
const $ = (id) => document.getElementById(id);
const keyInput = $("key");
keyInput.value = localStorage.getItem("episodic-key") || "";

function authHeaders() {
  const k = keyInput.value.trim();
  return k ? { "Authorization": "Bearer " + k } : {};
}

// fetch with the key; a JSON error's message becomes the thrown Error's.
async function api(path, options = {}) {
  const r = await fetch(path, { ...options, headers: { ...authHeaders(), ...(options.headers || {}) } });
  if (!r.ok) {
    let message = r.status + " " + r.statusText;
    try { message = (await r.json()).error.message; } catch (e) { /* not JSON */ }
    throw new Error(message);
  }
  return r;
}

async function objectUrl(path, options) {
  const r = await api(path, options);
  return URL.createObjectURL(await r.blob());
}

function setStatus(el, text, isError) {
  el.textContent = text;
  el.classList.toggle("error", !!isError);
}

function segment(ep) {
  if (ep.start_s === null && ep.end_s === null) return "";
  return " [" + (ep.start_s ?? 0).toFixed(2) + "–" + (ep.end_s ?? 0).toFixed(2) + " s]";
}

function basename(s) { return String(s).split("/").pop(); }

function card(ep, match) {
  const d = document.createElement("div");
  d.className = match ? "card match" : "card episode";
  d.dataset.id = ep.id;
  const title = document.createElement("div");
  title.className = "title";
  title.textContent = (match ? "#" + ep.rank + "  " : "") + (ep.label || "(unlabelled)");
  const meta = document.createElement("div");
  meta.className = "meta";
  meta.textContent = "id " + ep.id + " · " + basename(ep.source) + segment(ep);
  meta.title = ep.source;
  d.append(title);
  if (match) {
    const s = document.createElement("div");
    s.className = "score";
    s.textContent = "score " + ep.score.toFixed(4);
    d.append(s);
  }
  d.append(meta);
  const frames = document.createElement("div");
  frames.className = "frames";
  for (const url of ep.key_frames) {
    const img = document.createElement("img");
    img.alt = "key frame";
    frames.append(img);
    objectUrl(url).then((u) => { img.src = u; }).catch(() => { img.alt = "unavailable"; });
  }
  d.append(frames);
  d.addEventListener("click", () => showEpisode(ep.id));
  return d;
}

// ---- memory summary and live updates ----
async function loadSummary() {
  try {
    const m = await (await api("/v1/memory")).json();
    $("summary").textContent = m.episodes + " episodes · model " + m.model.name + " (" +
        m.latent_dim + "-float latents, " + m.frames_in + " frames in at " + m.image_size + " px)";
  } catch (e) {
    $("summary").textContent = e.message;
  }
}

async function listen() {
  try {
    const r = await api("/v1/events");
    const reader = r.body.getReader();
    const decoder = new TextDecoder();
    let buffer = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buffer += decoder.decode(value, { stream: true });
      let i;
      while ((i = buffer.indexOf("\n\n")) >= 0) {
        const chunk = buffer.slice(0, i);
        buffer = buffer.slice(i + 2);
        if (/^event: (memorised|removed)$/m.test(chunk)) { loadSummary(); browse(); }
      }
    }
  } catch (e) { /* the server went away or needs a key: try again later */ }
  setTimeout(listen, 5000);
}

// ---- recall ----
function dropZone(zone, input, onFile) {
  zone.addEventListener("dragover", (e) => { e.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    zone.classList.remove("over");
    if (e.dataTransfer.files.length) onFile(e.dataTransfer.files[0]);
  });
  input.addEventListener("change", () => { if (input.files.length) onFile(input.files[0]); input.value = ""; });
}

function preview(file) {
  const q = $("recall-query");
  q.replaceChildren();
  const url = URL.createObjectURL(file);
  let el;
  if (file.type.startsWith("image/")) { el = document.createElement("img"); el.src = url; }
  else if (file.type.startsWith("video/")) {
    el = document.createElement("video");
    el.muted = true; el.loop = true; el.autoplay = true; el.playsInline = true;
    el.addEventListener("error", () => el.remove());  // a format this browser cannot play
    el.src = url;
  }
  const name = document.createElement("span");
  name.textContent = "query: " + file.name + " (" + Math.round(file.size / 1024) + " KiB)";
  if (el) q.append(el);
  q.append(name);
}

async function recall(file) {
  const status = $("recall-status");
  preview(file);
  setStatus(status, "recalling…");
  $("matches").replaceChildren();
  const p = new URLSearchParams({ top: $("recall-top").value, metric: $("recall-metric").value,
                                  pca: $("recall-pca").value.trim() || "none" });
  if ($("recall-label").value.trim()) p.append("label", $("recall-label").value.trim());
  if ($("recall-group").checked) p.append("group_by", "source");
  const form = new FormData();
  form.append("file", file, file.name);
  try {
    const t0 = performance.now();
    const j = await (await api("/v1/recall?" + p, { method: "POST", body: form })).json();
    const ms = Math.round(performance.now() - t0);
    setStatus(status, j.matches.length + " matches among " + j.searched + " episodes (" + j.metric +
              ", pca " + j.pca + ", " + ms + " ms)");
    for (const m of j.matches) $("matches").append(card(m, true));
  } catch (e) {
    setStatus(status, e.message, true);
  }
}

// ---- act ----
async function act(file) {
  const status = $("act-status");
  setStatus(status, "recalling the motion…");
  $("act-picture").hidden = true;
  $("act-summary").hidden = true;
  const form = new FormData();
  form.append("file", file, file.name);
  try {
    const j = await (await api("/v1/act", { method: "POST", body: form })).json();
    $("act-picture").src = j.picture;
    $("act-picture").alt = "recalled motion drawn on the scene";
    $("act-picture").hidden = false;
    const ep = j.episode;
    const o = j.scene.object;
    $("act-summary").textContent =
        "recalled episode #" + ep.id + " '" + (ep.label || "-") + "' (score " + ep.score.toFixed(4) + ")\n" +
        "object at (" + o.x.toFixed(1) + ", " + o.y.toFixed(1) + ") px, " + o.from + "\n" +
        "motion: " + j.trajectory.length + " samples over " + j.duration_s.toFixed(2) + " s, from (" +
        j.start.x.toFixed(1) + ", " + j.start.y.toFixed(1) + ") to (" + j.goal.x.toFixed(1) + ", " +
        j.goal.y.toFixed(1) + ")";
    $("act-summary").hidden = false;
    setStatus(status, "");
  } catch (e) {
    setStatus(status, e.message, true);
  }
}

// ---- one episode ----
async function showEpisode(id) {
  const sec = $("episode-section");
  sec.hidden = false;
  const status = $("episode-status");
  setStatus(status, "decoding…");
  try {
    const ep = await (await api("/v1/episodes/" + id)).json();
    $("episode-title").textContent = "Episode " + ep.id + " · " + (ep.label || "(unlabelled)");
    $("episode-meta").textContent = ep.source + segment(ep) + " · memorised " + ep.created_at +
        (ep.metadata ? " · " + JSON.stringify(ep.metadata) : "");
    const frames = $("episode-frames");
    frames.replaceChildren();
    for (const url of ep.key_frames) {
      const img = document.createElement("img");
      img.className = "big";
      img.alt = "key frame";
      frames.append(img);
      img.src = await objectUrl(url);
    }
    const post = { method: "POST" };
    $("episode-recon").src = await objectUrl("/v1/episodes/" + id + "/reconstruct?format=webm", post);
    $("episode-pred").src = await objectUrl("/v1/predict?format=webm&id=" + id, post);
    $("episode-recon-strip").src = await objectUrl("/v1/episodes/" + id + "/reconstruct?format=png", post);
    $("episode-pred-strip").src = await objectUrl("/v1/predict?format=png&id=" + id, post);
    setStatus(status, "");
    sec.scrollIntoView({ behavior: "smooth", block: "nearest" });
  } catch (e) {
    setStatus(status, e.message, true);
  }
}
$("episode-close").addEventListener("click", () => { $("episode-section").hidden = true; });

// ---- browse ----
const page = { offset: 0, limit: 24, total: 0 };
async function browse() {
  const p = new URLSearchParams({ offset: page.offset, limit: page.limit });
  if ($("browse-label").value.trim()) p.append("label", $("browse-label").value.trim());
  if ($("browse-source").value.trim()) p.append("source", $("browse-source").value.trim());
  if ($("browse-since").value.trim()) p.append("since", $("browse-since").value.trim());
  try {
    const j = await (await api("/v1/episodes?" + p)).json();
    page.total = j.total;
    const list = $("episodes");
    list.replaceChildren();
    for (const e of j.episodes) list.append(card(e, false));
    const last = Math.min(page.offset + page.limit, j.total);
    $("browse-info").textContent = j.total ? (page.offset + 1) + "–" + last + " of " + j.total : "no episodes";
    $("browse-prev").disabled = page.offset === 0;
    $("browse-next").disabled = last >= j.total;
  } catch (e) {
    $("browse-info").textContent = e.message;
  }
}
$("browse-apply").addEventListener("click", () => { page.offset = 0; browse(); });
$("browse-prev").addEventListener("click", () => { page.offset = Math.max(0, page.offset - page.limit); browse(); });
$("browse-next").addEventListener("click", () => { page.offset += page.limit; browse(); });

keyInput.addEventListener("change", () => {
  localStorage.setItem("episodic-key", keyInput.value.trim());
  loadSummary();
  browse();
});
dropZone($("recall-drop"), $("recall-file"), recall);
dropZone($("act-drop"), $("act-file"), act);
loadSummary();
browse();
listen();
</script>
</body>
</html>
)HTML";
}  // namespace

const std::string& web_page_html() {
  static const std::string s = kPage;
  return s;
}

}  // namespace episodic::service
