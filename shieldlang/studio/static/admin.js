// The researcher's view: progress of every participant, and the CSV export. The token is
// printed by `shieldlang studio --study` at start; it travels as a Bearer header.
const $ = (id) => document.getElementById(id);
let token = new URLSearchParams(location.search).get("token") || "";
let timer = null;

function cell(row, text) { const td = document.createElement("td"); td.textContent = text; row.appendChild(td); }

function where(at) {
  if (at.kind === "questionnaire") return `${at.questionnaire}${at.condition ? " after " + at.condition : ""}`;
  if (at.kind === "task") return `robot under ${at.condition}`;
  return at.kind;
}

async function refresh() {
  const response = await fetch("/api/admin/progress", { headers: { Authorization: `Bearer ${token}` } });
  const data = await response.json();
  if (!response.ok) { $("error").textContent = `${data.error} (${data.hint})`; $("export").classList.add("hidden"); return; }
  $("error").textContent = "";
  $("title").textContent = `${data.title}: admin`;
  const done = data.participants.filter((p) => p.finished).length;
  $("summary").textContent = `${data.participants.length} participants, ${done} finished, ${data.answers} answers stored`;
  const body = $("people").querySelector("tbody");
  body.replaceChildren();
  for (const p of data.participants) {
    const row = document.createElement("tr");
    row.dataset.code = p.code;
    cell(row, p.position + 1); cell(row, p.code); cell(row, p.order.join(" ")); cell(row, where(p.at));
    cell(row, `${p.step} / ${p.steps - 1}`); cell(row, p.answers); cell(row, p.resume_key);
    cell(row, p.updated.replace("T", " ").slice(0, 19)); cell(row, p.finished ? "yes" : "");
    body.appendChild(row);
  }
  $("export").href = `/api/admin/export.csv?token=${encodeURIComponent(token)}`;
  $("export").classList.remove("hidden");
  document.body.dataset.ready = "true";
}

$("token").value = token;
$("token-form").addEventListener("submit", (event) => {
  event.preventDefault();
  token = $("token").value.trim();
  clearInterval(timer);
  refresh();
  timer = setInterval(refresh, 5000);
});
if (token) { refresh(); timer = setInterval(refresh, 5000); }
