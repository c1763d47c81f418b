// The free studio: the drawing is sent to /api/build, which answers the checked spec text;
// hand edits of the text are checked by /api/check; Train streams /api/train.
import { Board, Player, streamEvents } from "/static/board.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
let config = null;
let lastView = null;
let checkTimer = null;
let running = null;

async function post(url, body) {
  try {
    const response = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    return { ok: response.ok, status: response.status, data: await response.json() };
  } catch (error) {
    return { ok: false, status: 0, data: { error: "cannot reach the studio server", hint: "is `shieldlang studio` still running?" } };
  }
}

const board = new Board($("board"), { tool: () => document.querySelector("input[name=tool]:checked").value });
const player = new Player({ board, log: $("log"), bubble: $("bubble"), status: $("status"), curve: $("curve"), speed: $("speed") });

function preference() {
  const chosen = document.querySelector("input[name=preference]:checked");
  if (!chosen) return "";
  return chosen.value === "custom" ? $("sentence").value.trim() : chosen.value;
}

function showDiagnostics(list) {
  const ul = $("diagnostics");
  ul.replaceChildren();
  for (const d of list) {
    const li = document.createElement("li");
    const pre = document.createElement("pre");
    pre.textContent = d.text;
    pre.dataset.line = d.line;
    pre.addEventListener("click", () => selectLine(d.line, d.column, d.width));
    li.appendChild(pre);
    ul.appendChild(li);
  }
  $("check-state").textContent = list.length ? `${list.length} error${list.length > 1 ? "s" : ""}` : "checked: no errors";
  $("check-state").className = list.length ? "error" : "ok";
  $("train").disabled = list.length > 0;
}

function selectLine(line, column, width) {
  const text = $("source").value;
  let offset = 0;
  for (let i = 1; i < line; i++) offset = text.indexOf("\n", offset) + 1;
  $("source").focus();
  $("source").setSelectionRange(offset + column - 1, offset + column - 1 + (width || 1));
}

function showView(view) {
  lastView = view;
  board.setOverlay($("overlay").checked && view ? view : null);
}

async function rebuild() {
  const drawing = { ...board.drawing(), preference: preference() };
  showBuilt(await post("/api/build", { drawing }));
}

function showBuilt({ ok, data }) {
  if (!ok) { $("preference-error").textContent = `${data.error}${data.hint ? " (" + data.hint + ")" : ""}`; return; }
  $("source").value = data.source;
  const p = data.preference_error;
  $("preference-error").textContent = p ? `${p.message}. ${p.hint || ""}` : "";
  showDiagnostics(data.diagnostics);
  showView(data.view);
}

async function checkText() {
  const { ok, data } = await post("/api/check", { source: $("source").value });
  if (!ok) { showDiagnostics([{ line: 1, column: 1, width: 1, text: `${data.error}${data.hint ? "\nhint: " + data.hint : ""}` }]); return; }
  showDiagnostics(data.diagnostics);
  if (data.view) {
    const v = data.view;
    board.setDrawing({ rows: v.rows, cols: v.cols, start: v.start, goal: v.goal, obstacles: v.obstacles });
    $("rows").value = v.rows; $("cols").value = v.cols;
  }
  showView(data.view);
}

async function train() {
  if (running) running.abort();
  running = new AbortController();
  player.reset();
  const body = { source: $("source").value, condition: $("condition").value, episodes: Number($("episodes").value), seed: Number($("seed").value) };
  try {
    await streamEvents("/api/train", body, (event) => player.push(event), running.signal);
  } catch (error) {
    if (error.name !== "AbortError") player.push({ type: "error", message: String(error) });
  }
}

async function start() {
  // The first drawing's spec is asked for at once, alongside the configuration: neither waits.
  board.setDrawing({ rows: 5, cols: 6, start: [4, 0], goal: [0, 5], obstacles: [[1, 2], [1, 3], [2, 2], [3, 2], [3, 4]] });
  const first = post("/api/build", { drawing: { ...board.drawing(), preference: "clockwise" } });
  config = await (await fetch("/api/config")).json();
  for (const p of config.preferences) {
    const label = document.createElement("label");
    label.innerHTML = `<input type="radio" name="preference" value="${p.key}"> ${p.sentence}`;
    $("preferences").appendChild(label);
  }
  document.querySelector("input[name=preference]").checked = true;
  for (const c of config.conditions) {
    const option = document.createElement("option");
    option.value = c.name; option.textContent = `${c.name}: ${c.description}`;
    $("condition").appendChild(option);
  }
  $("condition").value = "L3";
  $("speed").value = params.get("speed") || "8";
  const speedLabel = () => { $("speed-label").textContent = `${$("speed").value} moves/s`; };
  speedLabel();
  $("speed").addEventListener("input", speedLabel);
  board.onChange(rebuild);
  for (const input of document.querySelectorAll("input[name=preference]")) input.addEventListener("change", rebuild);
  $("sentence").addEventListener("input", () => { $("custom-choice").checked = true; clearTimeout(checkTimer); checkTimer = setTimeout(rebuild, 300); });
  const resize = () => {
    const rows = Number($("rows").value), cols = Number($("cols").value);
    if (rows >= 2 && cols >= 2 && rows <= config.max_side && cols <= config.max_side) board.resize(rows, cols);
    else $("preference-error").textContent = `rows and columns from 2 to ${config.max_side}`;
  };
  $("rows").addEventListener("change", resize);
  $("cols").addEventListener("change", resize);
  $("overlay").addEventListener("change", () => showView(lastView));
  $("source").addEventListener("input", () => { clearTimeout(checkTimer); checkTimer = setTimeout(checkText, 300); });
  $("open").addEventListener("change", async () => { const file = $("open").files[0]; if (file) { $("source").value = await file.text(); await checkText(); } });
  $("download").addEventListener("click", () => {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(new Blob([$("source").value], { type: "text/plain" }));
    a.download = "studio.shield"; a.click();
  });
  $("train").addEventListener("click", train);
  $("skip").addEventListener("click", () => player.skip());
  showBuilt(await first);
  document.body.dataset.ready = "true";
}

start();
