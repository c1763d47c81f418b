// The participant's page: enter a code, then one screen per step of the session. Every answer
// is sent the moment it is given (and stored in its own transaction); the server decides which
// step, condition and questionnaire it belongs to.
import { Board, Player, streamEvents } from "/static/board.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
let state = null;
let config = null;
let board = null;
let player = null;

async function call(method, url, body) {
  let response;
  try {
    response = await fetch(url, { method, headers: { "Content-Type": "application/json" }, body: body ? JSON.stringify(body) : undefined });
  } catch (error) {
    return { ok: false, status: 0, data: { error: "cannot reach the study server", hint: "your answers so far are saved; try again in a moment" } };
  }
  let data = {};
  try { data = await response.json(); } catch (_) { /* empty */ }
  return { ok: response.ok, status: response.status, data };
}

function message(data) { return `${data.error}${data.hint ? " (" + data.hint + ")" : ""}`; }

function show(id) {
  for (const section of document.querySelectorAll("main > section")) section.classList.toggle("hidden", section.id !== id);
  document.body.dataset.screen = id;
}

function render(next) {
  state = next;
  $("who").textContent = `participant ${state.code} \u00b7 step ${state.step + 1} of ${state.steps}`;
  $("progress").firstElementChild.style.width = `${(100 * state.step) / (state.steps - 1)}%`;
  const kind = state.current.kind;
  if (kind === "intro") { $("intro-text").textContent = state.intro; $("resume-shown").textContent = state.resume_key; show("intro"); }
  else if (kind === "questionnaire") renderQuestionnaire();
  else if (kind === "task") renderTask();
  else show("done");
}

async function next(button) {
  if (button) button.disabled = true;
  const { ok, data } = await call("POST", "/api/study/next", { step: state.step });
  if (button) button.disabled = false;
  if (!ok) {
    const target = state.current.kind === "task" ? $("task-error") : $("q-error");
    target.textContent = message(data);
    if (state.current.kind === "questionnaire") markMissing();
    return;
  }
  window.scrollTo(0, 0);
  render(data);
}

function markMissing() {
  for (const fieldset of $("q-form").querySelectorAll("fieldset.item")) fieldset.classList.toggle("missing", fieldset.dataset.required === "true" && !fieldset.dataset.answered);
}

async function answer(fieldset, item, value) {
  const { ok, data } = await call("POST", "/api/study/answer", { step: state.step, item, value });
  const tick = fieldset.querySelector(".saved");
  if (ok) { fieldset.dataset.answered = "true"; fieldset.classList.remove("missing"); tick.classList.add("shown"); $("q-error").textContent = ""; }
  else { tick.classList.remove("shown"); $("q-error").textContent = message(data); }
}

function renderQuestionnaire() {
  const q = state.questionnaire;
  $("q-title").textContent = state.position ? `${q.title} (robot ${state.position} of ${state.conditions})` : q.title;
  $("q-instructions").textContent = q.instructions || "";
  $("q-error").textContent = "";
  const form = $("q-form");
  form.replaceChildren();
  for (const item of q.items) {
    const fieldset = document.createElement("fieldset");
    fieldset.className = "item"; fieldset.dataset.item = item.id; fieldset.dataset.required = String(item.required);
    const legend = document.createElement("legend");
    legend.textContent = item.text;
    const tick = document.createElement("span");
    tick.className = "saved"; tick.textContent = "\u2713 saved";
    legend.appendChild(tick);
    fieldset.appendChild(legend);
    const given = state.answers[item.id];
    if (given !== undefined) { fieldset.dataset.answered = "true"; tick.classList.add("shown"); }
    if (item.type === "likert" || item.type === "choice") {
      const box = document.createElement("div");
      box.className = item.type === "likert" ? "likert" : "row";
      const values = item.type === "likert" ? Array.from({ length: item.points }, (_, i) => String(i + 1)) : item.options;
      if (item.type === "likert") { const low = document.createElement("span"); low.className = "anchor"; low.textContent = item.low; box.appendChild(low); }
      for (const value of values) {
        const label = document.createElement("label");
        const input = document.createElement("input");
        input.type = "radio"; input.name = item.id; input.value = value; input.checked = given === value;
        input.addEventListener("change", () => answer(fieldset, item.id, item.type === "likert" ? Number(value) : value));
        label.append(input, document.createTextNode(value));
        box.appendChild(label);
      }
      if (item.type === "likert") { const high = document.createElement("span"); high.className = "anchor"; high.textContent = item.high; box.appendChild(high); }
      fieldset.appendChild(box);
    } else {
      const input = document.createElement(item.type === "text" ? "textarea" : "input");
      if (item.type === "number") { input.type = "number"; if (item.min !== null) input.min = item.min; if (item.max !== null) input.max = item.max; }
      input.name = item.id;
      if (given !== undefined) input.value = given;
      input.addEventListener("change", () => answer(fieldset, item.id, input.value));
      fieldset.appendChild(input);
    }
    form.appendChild(fieldset);
  }
  show("questionnaire");
}

function preference() {
  const chosen = document.querySelector("#task input[name=preference]:checked");
  if (!chosen) return "";
  return chosen.value === "custom" ? $("sentence").value.trim() : chosen.value;
}

function renderTask() {
  const task = state.task;
  $("task-title").textContent = `Robot ${state.position} of ${state.conditions}`;
  $("task-error").textContent = "";
  const drawing = task.drawing;
  const start = task.start;
  board = new Board($("board"), {
    rows: task.rows, cols: task.cols, start, goal: drawing ? drawing.goal : [0, task.cols - 1], obstacles: drawing ? drawing.obstacles : [],
    tool: () => document.querySelector("#task input[name=tool]:checked").value, editable: task.policy === "participant" || (task.policy === "participant-once" && !task.drawing), fixedStart: true,
  });
  if (task.view) board.setDrawing({ rows: task.view.rows, cols: task.view.cols, start: task.view.start, goal: task.view.goal, obstacles: task.view.obstacles });
  player = new Player({ board, log: $("log"), bubble: $("bubble"), status: $("status"), curve: $("curve"), speed: $("speed") });
  player.onDone = () => { $("task-next").disabled = false; };
  $("task-next").disabled = !task.trained;
  for (const input of document.querySelectorAll("#task input[name=preference]")) input.checked = false;
  if (drawing && drawing.preference) {
    const match = document.querySelector(`#task input[name=preference][value="${drawing.preference}"]`);
    if (match) match.checked = true;
  }
  show("task");
}

async function train() {
  const chosen = preference();
  if (!chosen && state.task.policy !== "fixed") { $("task-error").textContent = "please choose how you would like the robot to move"; return; }
  $("task-error").textContent = "";
  $("train").disabled = true;
  board.editable = false;
  player.reset();
  try {
    await streamEvents("/api/study/train", { drawing: { ...board.drawing(), preference: chosen } }, (event) => player.push(event));
  } catch (error) {
    player.push({ type: "error", message: String(error) });
  }
  $("train").disabled = false;
  board.editable = state.task.policy === "participant";
}

async function start() {
  config = await (await fetch("/api/config")).json();
  $("title").textContent = config.title;
  document.title = config.title;
  for (const p of config.preferences) {
    const label = document.createElement("label");
    label.innerHTML = `<input type="radio" name="preference" value="${p.key}"> ${p.sentence}`;
    $("preferences").appendChild(label);
  }
  $("free-text-row").classList.toggle("hidden", !config.free_text);
  $("speed").value = params.get("speed") || "8";
  $("enter-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const { ok, data } = await call("POST", "/api/study/enter", { code: $("code").value, resume_key: $("resume-key").value });
    if (!ok) { $("enter-error").textContent = message(data); return; }
    render(data);
  });
  for (const button of document.querySelectorAll("button.next")) if (button.id !== "task-next" && button.id !== "q-next") button.addEventListener("click", () => next(button));
  $("q-next").addEventListener("click", () => next($("q-next")));
  $("task-next").addEventListener("click", () => next($("task-next")));
  $("train").addEventListener("click", train);
  const { ok, status, data } = await call("GET", "/api/study/state");
  if (ok) render(data);
  else if (status === 401) show("enter");
  else { show("enter"); $("enter-error").textContent = message(data); }
  document.body.dataset.ready = "true";
}

start();
