// The console page: draws what the server pushes on /ws (JPEG images, JSON state) and posts the controls.
"use strict";

const BEHAVIOURS = ["cruise", "approach", "follow", "court", "avoid", "static", "hover", "playback", "auto"];
const $ = (id) => document.getElementById(id);
// what is drawn over the camera image (console/draw.py's overlay), as the legend shows it
const COLOURS = { contour: "rgb(80,220,80)", midline: "rgb(255,230,0)", bones: "rgb(230,60,255)", head: "rgb(255,40,40)", zone: "rgb(0,200,255)" };
let images = 0, lastState = null;

function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws" + location.search);
  ws.binaryType = "blob";
  ws.onopen = () => { $("link").textContent = "live"; $("link").className = "badge up"; };
  ws.onclose = () => { $("link").textContent = "disconnected"; $("link").className = "badge down"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") { lastState = JSON.parse(ev.data); render(lastState); return; }
    showImage(ev.data).finally(() => { if (ws.readyState === WebSocket.OPEN) ws.send("next"); });  // ready for the next
  };
}

// an image message: 4-byte little-endian header length, the JSON header {seq, overlay}, the JPEG
async function showImage(blob) {
  try {
    const n = new DataView(await blob.slice(0, 4).arrayBuffer()).getUint32(0, true);
    const header = JSON.parse(await blob.slice(4, 4 + n).text());
    const bitmap = await createImageBitmap(blob.slice(4 + n, blob.size, "image/jpeg"));
    const canvas = $("camera");
    if (canvas.width !== bitmap.width || canvas.height !== bitmap.height) { canvas.width = bitmap.width; canvas.height = bitmap.height; }
    const g = canvas.getContext("2d");
    g.drawImage(bitmap, 0, 0);
    bitmap.close();
    drawOverlay(g, header.overlay || {});
    images += 1;
    canvas.dataset.images = String(images);
    canvas.dataset.seq = String(header.seq);
  } catch (err) { console.error("camera image:", err); }
}

function polyline(g, points, closed, colour) {
  if (!points || points.length < 2) return;
  g.strokeStyle = colour; g.beginPath();
  points.forEach(([x, y], k) => (k ? g.lineTo(x, y) : g.moveTo(x, y)));
  if (closed) g.closePath();
  g.stroke();
}

function drawOverlay(g, o) {
  g.lineWidth = 1.5; g.font = "12px sans-serif";
  for (const z of o.zones || []) {
    polyline(g, z.points, true, COLOURS.zone);
    // the name inside the zone's top-left corner, kept on the image
    const x = Math.min(...z.points.map((p) => p[0])), y = Math.min(...z.points.map((p) => p[1]));
    g.fillStyle = COLOURS.zone;
    g.fillText(z.name, Math.max(2, Math.min(x + 3, g.canvas.width - g.measureText(z.name).width - 2)), Math.max(12, y + 14));
  }
  polyline(g, o.contour, true, COLOURS.contour);
  polyline(g, o.joints, false, COLOURS.bones);
  polyline(g, o.midline, false, COLOURS.midline);
  g.fillStyle = COLOURS.bones;
  for (const [x, y] of (o.joints || []).slice(1)) { g.beginPath(); g.arc(x, y, 2, 0, 2 * Math.PI); g.fill(); }
  if (o.head) { g.strokeStyle = COLOURS.head; g.lineWidth = 2; g.beginPath(); g.arc(o.head[0], o.head[1], 5, 0, 2 * Math.PI); g.stroke(); }
}

let imagesBefore = 0;
setInterval(() => { $("image-rate").textContent = (images - imagesBefore) + " images/s"; imagesBefore = images; }, 1000);

function fmt(v, digits = 1) { return v === null || v === undefined ? "-" : Number(v).toFixed(digits); }

function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

// a small plot of [[age_s, p50, p99], ...] over the last minute: p50 solid, p99 faint
function plot(canvas, points, label) {
  const w = canvas.width = canvas.clientWidth * devicePixelRatio, h = canvas.height = 46 * devicePixelRatio;
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, w, h);
  if (!points.length) return;
  // the scale: the 90th percentile of the seconds' p99, so one spike (a start-up) does not flatten the rest
  const tops = points.map((p) => p[2] || p[1] || 0).sort((a, b) => a - b);
  const top = Math.max(1, tops[Math.floor(0.9 * (tops.length - 1))]) * 1.25;
  const x = (age) => w * (1 + age / 60), y = (v) => Math.max(0, h - (h - 10) * v / top);
  for (const [i, colour] of [[2, "rgba(255,160,90,0.55)"], [1, "rgb(110,200,255)"]]) {
    g.strokeStyle = colour; g.lineWidth = devicePixelRatio; g.beginPath();
    points.forEach((p, k) => (k ? g.lineTo(x(p[0]), y(p[i])) : g.moveTo(x(p[0]), y(p[i]))));
    g.stroke();
  }
  g.fillStyle = "#8593a3"; g.font = (10 * devicePixelRatio) + "px sans-serif";
  g.fillText(label + " ≤ " + top.toFixed(1) + " ms, last 60 s", 3, 10 * devicePixelRatio);
}

function nodePanel(id, title) {
  let box = $(id);
  if (!box) {
    box = el("div", { id, class: "node" });
    box.innerHTML = '<div class="title"><span class="name"></span><span class="badge state"></span></div><table></table><canvas class="plot"></canvas>';
    box.querySelector(".name").textContent = title;
    $("nodes").appendChild(box);
  }
  return box;
}

function rows(table, pairs) {
  table.innerHTML = "";
  for (const [k, v, cls] of pairs) {
    const tr = el("tr"); tr.appendChild(el("td", {}, k));
    const td = el("td", { class: "v " + (cls || "") }, String(v)); tr.appendChild(td); table.appendChild(tr);
  }
}

function renderNodes(state) {
  for (const n of state.nodes) {
    const box = nodePanel("node-" + n.name.replace(".", "-"), n.name);
    box.dataset.name = n.name; box.dataset.state = n.state; box.dataset.rate = n.rate_hz === undefined ? "" : n.rate_hz;
    const badge = box.querySelector(".state"); badge.textContent = n.state; badge.className = "badge state " + n.state;
    const pairs = [["rate /s", fmt(n.rate_hz), "rate"], ["skipped", n.skipped ?? "-"], ["errors", n.errors ?? "-"],
      ["latency p50 ms", fmt(n.p50_ms, 2)], ["latency p99 ms", fmt(n.p99_ms, 2)]];
    for (const [k, v] of Object.entries(n.figures || {})) if (k.startsWith("behaviour")) pairs.push([k, v, "fig"]);
    rows(box.querySelector("table"), pairs);
    plot(box.querySelector("canvas"), n.history || [], "latency p50");
  }
  for (const [name, e] of Object.entries(state.end_to_end || {})) {
    const box = nodePanel("e2e-" + name, "end to end, " + name);
    box.dataset.name = "end_to_end." + name;
    const badge = box.querySelector(".state"); badge.textContent = ""; badge.className = "badge state";
    rows(box.querySelector("table"), [["exposure → shown", ""], ["p50 ms (5 s)", fmt(e.recent.p50, 2)], ["p99 ms (5 s)", fmt(e.recent.p99, 2)], ["frames (5 s)", e.recent.n]]);
    plot(box.querySelector("canvas"), e.history || [], "p50 / p99");
  }
}

// the virtual fish on a display: the screen seen from the tank (x right, y up, mm from its centre), and
// below it the view from above (x right, depth behind the glass down), with the heading
function drawScreen(canvas, d) {
  const w = canvas.width = canvas.clientWidth * devicePixelRatio;
  const sw = d.width_mm || 500, sh = d.height_mm || 300, s = w / sw, front = sh * s, topH = 0.35 * front;
  const h = canvas.height = front + topH + 4;
  const g = canvas.getContext("2d");
  g.fillStyle = "#0b2030"; g.fillRect(0, 0, w, front);
  g.fillStyle = "#101a22"; g.fillRect(0, front + 4, w, topH);
  const f = d.fish;
  g.fillStyle = "#8593a3"; g.font = (10 * devicePixelRatio) + "px sans-serif";
  g.fillText(sw.toFixed(0) + " x " + sh.toFixed(0) + " mm", 4, 12 * devicePixelRatio);
  g.fillText("from above", 4, front + 4 + 11 * devicePixelRatio);
  if (!f || f.blank || f.x_mm === null || f.x_mm === undefined) return;
  const cx = w / 2 + f.x_mm * s, cy = front / 2 - f.y_mm * s, len = 40 * s;
  const dx = Math.cos(f.heading), dz = Math.sin(f.heading);
  g.strokeStyle = "rgb(255,200,90)"; g.fillStyle = "rgb(255,200,90)"; g.lineWidth = 2 * devicePixelRatio;
  g.beginPath(); g.arc(cx, cy, 5 * devicePixelRatio, 0, 2 * Math.PI); g.fill();
  g.beginPath(); g.moveTo(cx, cy); g.lineTo(cx + dx * len, cy); g.stroke();
  const tz = front + 4 + Math.min(topH - 4, 4 + (f.depth_mm || 0) * s);
  g.beginPath(); g.arc(cx, tz, 4 * devicePixelRatio, 0, 2 * Math.PI); g.fill();
  g.beginPath(); g.moveTo(cx, tz); g.lineTo(cx + dx * len, tz + dz * len); g.stroke();
}

function renderDisplays(state) {
  const box = $("displays"), controls = $("behaviours");
  for (const [name, d] of Object.entries(state.displays || {})) {
    let panel = $("display-" + name);
    if (!panel) {
      panel = el("div", { id: "display-" + name, class: "display" });
      panel.innerHTML = '<div class="title"></div><canvas class="screen"></canvas>';
      box.appendChild(panel);
      const row = el("div", { class: "row", id: "behaviours-" + name });
      row.appendChild(el("span", { class: "muted" }, name + ":"));
      for (const b of BEHAVIOURS) {
        const btn = el("button", { id: "behaviour-" + name + "-" + b, "data-behaviour": b }, b);
        btn.onclick = () => send({ command: "behaviour", args: { name: b, display: name } });
        row.appendChild(btn);
      }
      controls.appendChild(row);
    }
    const f = d.fish;
    panel.querySelector(".title").textContent = name + (f && f.blank ? ": blank" : f ? ": " + f.behaviour + ", x " + fmt(f.x_mm, 0) + " mm, y " + fmt(f.y_mm, 0) +
      " mm, depth " + fmt(f.depth_mm, 0) + " mm, heading " + fmt(f.heading * 180 / Math.PI, 0) + "°" : ": no stimulus yet");
    drawScreen(panel.querySelector("canvas"), d);
    for (const b of BEHAVIOURS) {
      const btn = $("behaviour-" + name + "-" + b);
      if (btn) btn.classList.toggle("current", !!f && f.behaviour === b);
    }
  }
}

function renderTrial(state) {
  const t = state.trial, box = $("trial");
  if (!t) { box.textContent = "no trial running"; return; }
  const pairs = [["phase", t.phase], ["time left", fmt(t.phase_time_left_s ?? t.time_left_s, 0) + " s"]];
  if (t.time_left_s !== undefined && t.phase_time_left_s !== undefined) pairs.push(["trial left", fmt(t.time_left_s, 0) + " s"]);
  for (const [zone, s] of Object.entries(t.time_in_zone_s || {})) pairs.push(["in " + zone, fmt(s, 1) + " s"]);
  pairs.push(["preference index", fmt(t.preference_index, 3)]);
  const table = el("table"); rows(table, pairs); box.innerHTML = ""; box.appendChild(table);
}

function renderAnswers(state) {
  const list = $("answers"); list.innerHTML = "";
  for (const a of (state.answers || []).slice().reverse()) {
    list.appendChild(el("li", { class: a.ok ? "ok" : "refused" }, a.command + ": " + a.answer));
  }
}

function render(state) { renderNodes(state); renderDisplays(state); renderTrial(state); renderAnswers(state); }

async function send(body) {
  const li = el("li", {}, body.command + ": sending…"); $("answers").prepend(li);
  try {
    const r = await fetch("/api/control", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    const a = await r.json();
    li.textContent = body.command + ": " + a.answer; li.className = a.ok ? "ok" : "refused";
  } catch (err) { li.textContent = body.command + ": " + err; li.className = "refused"; }
}

function mark() { send({ command: "mark", args: { label: $("mark-label").value.trim() || "mark" } }); }

document.addEventListener("DOMContentLoaded", () => {
  for (const id of ["record-start", "record-stop", "trial-stop"]) {
    const b = $(id); b.onclick = () => send({ command: b.dataset.command, args: { action: b.dataset.action } });
  }
  $("trial-start").onclick = () => send({ command: "trial", args: { action: "start", protocol: $("protocol").value.trim() } });
  $("mark").onclick = mark;
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "m" && !(ev.target instanceof HTMLInputElement)) mark();
  });
  connect();
});
