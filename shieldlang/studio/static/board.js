// The grid board, the playback of training and the learning curve: shared by the studio page
// and the study page. Plain ES module, no build step.

const SVG = "http://www.w3.org/2000/svg";
const CELL = 48;
const ARROWS = ["\u2191", "\u2192", "\u2193", "\u2190"]; // up right down left: the grid's action order
const DELTA = [[-1, 0], [0, 1], [1, 0], [0, -1]];

function el(name, attrs = {}, parent = null) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

export const key = (r, c) => `${r},${c}`;

// A clickable grid: obstacles, start and goal. `tool()` says what a click places.
export class Board {
  constructor(svg, { rows = 5, cols = 6, start = [4, 0], goal = [0, 5], obstacles = [], tool = () => "obstacle", editable = true, fixedStart = false } = {}) {
    this.svg = svg;
    this.tool = tool;
    this.editable = editable;
    this.fixedStart = fixedStart;
    this.listeners = [];
    this.setDrawing({ rows, cols, start, goal, obstacles });
  }
  onChange(fn) { this.listeners.push(fn); }
  drawing() {
    return { rows: this.rows, cols: this.cols, start: this.start, goal: this.goal, obstacles: [...this.obstacles].map((k) => k.split(",").map(Number)) };
  }
  setDrawing({ rows, cols, start, goal, obstacles }) {
    this.rows = rows; this.cols = cols; this.start = start; this.goal = goal;
    this.obstacles = new Set((obstacles || []).map(([r, c]) => key(r, c)));
    this.overlay = null; this.robot = null; this.visited = new Set();
    this.render();
  }
  resize(rows, cols) {
    const inside = ([r, c]) => r < rows && c < cols;
    const start = inside(this.start) ? this.start : [rows - 1, 0];
    let goal = inside(this.goal) ? this.goal : [0, cols - 1];
    if (key(...goal) === key(...start)) goal = [0, cols - 1];
    this.setDrawing({ rows, cols, start, goal, obstacles: this.drawing().obstacles.filter(inside) });
    this.changed();
  }
  changed() { for (const fn of this.listeners) fn(this.drawing()); }
  click(r, c) {
    if (!this.editable) return;
    const k = key(r, c), tool = this.tool();
    const isStart = key(...this.start) === k, isGoal = this.goal && key(...this.goal) === k;
    if (tool === "obstacle") {
      if (isStart || isGoal) return;
      if (this.obstacles.has(k)) this.obstacles.delete(k); else this.obstacles.add(k);
    } else if (tool === "goal") {
      if (isStart) return;
      this.obstacles.delete(k); this.goal = [r, c];
    } else if (tool === "start") {
      if (this.fixedStart || isGoal) return;
      this.obstacles.delete(k); this.start = [r, c];
    } else if (tool === "erase") {
      this.obstacles.delete(k);
    }
    this.render();
    this.changed();
  }
  setOverlay(view) { this.overlay = view; this.render(); }
  setRobot(state, trail = true) {
    if (state === null) { this.robot = null; this.visited = new Set(); }
    else { this.robot = [Math.floor(state / this.cols), state % this.cols]; if (trail) this.visited.add(key(...this.robot)); }
    this.renderRobot();
  }
  clearTrail() { this.visited = new Set(); this.render(); }
  render() {
    const svg = this.svg;
    svg.replaceChildren();
    svg.setAttribute("viewBox", `0 0 ${this.cols * CELL} ${this.rows * CELL}`);
    for (let r = 0; r < this.rows; r++) {
      for (let c = 0; c < this.cols; c++) {
        const k = key(r, c);
        let kind = this.obstacles.has(k) ? "obstacle" : this.goal && key(...this.goal) === k ? "goal" : key(...this.start) === k ? "start" : "";
        if (!kind && this.visited.has(k)) kind = "visited";
        const rect = el("rect", { x: c * CELL, y: r * CELL, width: CELL, height: CELL, class: `cell ${kind}`, "data-row": r, "data-col": c }, svg);
        rect.addEventListener("click", () => this.click(r, c));
        if (kind === "goal" || kind === "start") el("text", { x: c * CELL + CELL / 2 - 5, y: r * CELL + CELL / 2 + 5, class: "mark" }, svg).textContent = kind === "goal" ? "G" : "S";
      }
    }
    if (this.overlay) this.renderOverlay();
    this.robotNode = el("circle", { r: CELL * 0.28, class: "robot", visibility: "hidden" }, svg);
    this.renderRobot();
  }
  renderOverlay() {
    const { safe, preferred, cols } = this.overlay;
    if (cols !== this.cols || safe.length !== this.rows * this.cols) return;
    for (let s = 0; s < safe.length; s++) {
      const r = Math.floor(s / cols), c = s % cols;
      if (this.obstacles.has(key(r, c))) continue;
      const cx = c * CELL + CELL / 2, cy = r * CELL + CELL / 2;
      safe[s].forEach((ok, a) => {
        const [dr, dc] = DELTA[a];
        el("circle", { cx: cx + dc * CELL * 0.38, cy: cy + dr * CELL * 0.38, r: 3.2, class: ok ? "safe" : "unsafe" }, this.svg);
      });
      // A preferred move the safety rules forbid is drawn faint: the shield will say it could not.
      if (preferred[s] >= 0) el("text", { x: cx - 7, y: cy + 7, class: safe[s][preferred[s]] ? "pref" : "pref blocked" }, this.svg).textContent = ARROWS[preferred[s]];
    }
  }
  renderRobot() {
    if (!this.robotNode) return;
    if (!this.robot) { this.robotNode.setAttribute("visibility", "hidden"); return; }
    const [r, c] = this.robot;
    this.robotNode.setAttribute("cx", c * CELL + CELL / 2);
    this.robotNode.setAttribute("cy", r * CELL + CELL / 2);
    this.robotNode.setAttribute("visibility", "visible");
    for (const rect of this.svg.querySelectorAll("rect.cell")) {
      const k = key(rect.dataset.row, rect.dataset.col);
      if (this.visited.has(k) && !rect.classList.contains("obstacle") && !rect.classList.contains("goal") && !rect.classList.contains("start")) rect.classList.add("visited");
    }
  }
}

// The learning curve: reward per episode, growing as the playback advances.
export function drawCurve(svg, rewards, total) {
  const W = 400, H = 150, pad = 30;
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.replaceChildren();
  if (!rewards.length) return;
  const lo = Math.min(...rewards, 0), hi = Math.max(...rewards, 1);
  const n = Math.max(total || rewards.length, 2);
  const x = (i) => pad + (i / (n - 1)) * (W - pad - 8);
  const y = (v) => H - 18 - ((v - lo) / (hi - lo || 1)) * (H - 30);
  el("polyline", { points: rewards.map((v, i) => `${x(i).toFixed(1)},${y(v).toFixed(1)}`).join(" ") }, svg);
  el("text", { x: 2, y: y(hi) + 4 }, svg).textContent = String(Math.round(hi));
  el("text", { x: 2, y: y(lo) + 4 }, svg).textContent = String(Math.round(lo));
  el("text", { x: pad, y: H - 3 }, svg).textContent = "episode 1";
  el("text", { x: W - 70, y: H - 3 }, svg).textContent = `episode ${n}`;
}

// Reads a streamed NDJSON response, calling onEvent for each line as it arrives.
export async function streamEvents(url, body, onEvent, signal) {
  const response = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body), signal });
  if (!response.ok) {
    let error = { error: `the server answered ${response.status}` };
    try { error = await response.json(); } catch (_) { /* not JSON */ }
    onEvent({ type: "error", message: error.error, hint: error.hint || (error.diagnostics && error.diagnostics[0] && error.diagnostics[0].text) });
    return;
  }
  const reader = response.body.getReader();
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buffer += decoder.decode(value, { stream: true });
    let cut;
    while ((cut = buffer.indexOf("\n")) >= 0) {
      const line = buffer.slice(0, cut);
      buffer = buffer.slice(cut + 1);
      if (line.trim()) onEvent(JSON.parse(line));
    }
  }
}

// Plays the training back at a readable speed: a sample of the episodes (about ten, always the
// last) and the final greedy one, step by step, each explanation when its step is played.
export class Player {
  constructor({ board, log, bubble, status, curve, speed }) {
    Object.assign(this, { board, log, bubble, status, curve, speed });
    this.reset();
  }
  reset() {
    clearTimeout(this.timer);
    this.episodes = []; this.final = null; this.total = 0; this.summary = null; this.error = null;
    this.queue = []; this.current = null; this.stepIndex = 0; this.shownUpTo = -1; this.finished = false; this.finalPlayed = false;
    this.log.replaceChildren(); if (this.bubble) this.bubble.textContent = "";
    drawCurve(this.curve, [], 0);
    this.setStatus("", "idle");
  }
  setStatus(text, state) { this.status.textContent = text; this.status.dataset.state = state; }
  push(event) {
    if (event.type === "start") {
      this.total = event.episodes; this.stride = Math.max(1, Math.ceil(event.episodes / 10));
      this.setStatus(`training ${event.episodes} episodes under ${event.condition} (${event.description})`, "training");
    } else if (event.type === "queued") {
      this.setStatus("waiting for a free trainer\u2026", "queued");
    } else if (event.type === "episode") {
      this.episodes.push(event);
      if (event.episode % this.stride === 0 || event.episode === this.total - 1) this.queue.push(event);
    } else if (event.type === "final") {
      this.final = event; this.queue.push(event);
    } else if (event.type === "done") {
      this.summary = event.summary;
    } else if (event.type === "error") {
      this.error = event; this.setStatus(`error: ${event.message}${event.hint ? " (" + event.hint + ")" : ""}`, "error");
      return;
    }
    if (!this.timer && !this.current) this.tick();
  }
  skip() { this.queue = this.final ? [this.final] : this.queue.slice(-1); this.current = null; }
  delay() { return 1000 / Math.max(1, Number(this.speed.value) || 8); }
  tick() {
    this.timer = null;
    if (!this.current) {
      this.current = this.queue.shift() || null;
      this.stepIndex = 0;
      if (!this.current) {
        if (this.finalPlayed && this.summary && !this.finished) this.done();
        return; // wait for the next event
      }
      this.board.setRobot(null); this.board.clearTrail();
      const upTo = this.current.type === "final" ? this.episodes.length : this.current.episode + 1;
      drawCurve(this.curve, this.episodes.slice(0, upTo).map((e) => e.reward), this.total);
      this.shownUpTo = upTo - 1;
      this.explained = new Map(this.current.explanations.map((x) => [x.step, x]));
    }
    const ep = this.current;
    const label = ep.type === "final" ? "final greedy episode" : `episode ${ep.episode + 1} of ${this.total}`;
    this.board.setRobot(ep.path[this.stepIndex]);
    const said = this.explained.get(this.stepIndex);
    if (said) this.say(label, this.stepIndex, said);
    this.setStatus(`${label}: step ${this.stepIndex} of ${ep.steps}`, "playing");
    this.stepIndex += 1;
    if (this.stepIndex >= ep.path.length) {
      this.setStatus(`${label}: reward ${ep.reward.toFixed(0)} in ${ep.steps} steps${ep.reached_goal ? ", reached the goal" : ""}`, "playing");
      if (ep.type === "final") this.finalPlayed = true;
      this.current = null;
    }
    this.timer = setTimeout(() => this.tick(), this.current ? this.delay() : this.delay() * 3);
  }
  say(label, step, said) {
    const li = document.createElement("li");
    li.className = `explanation ${said.kind || ""}`;
    const where = document.createElement("span");
    where.className = "where"; where.textContent = `${label}, step ${step + 1}`;
    li.append(where, document.createTextNode(said.text));
    this.log.prepend(li);
    if (this.bubble) this.bubble.textContent = said.text;
  }
  done() {
    this.finished = true;
    const f = this.final;
    this.setStatus(`done: ${this.total} episodes; the learned route reaches the goal in ${f.steps} steps${f.reached_goal ? "" : " (it did not reach the goal)"}`, "done");
    if (this.onDone) this.onDone(this.summary);
  }
}
