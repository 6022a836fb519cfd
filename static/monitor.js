/* JPAL-HA Lab dashboard: live monitor of a study page.
 *
 * Listens to the Server-Sent Events stream (#monitor[data-stream-url], one JSON snapshot every
 * ~2 s) and re-renders the table. If EventSource is missing or errors, it polls
 * #monitor[data-poll-url] every 3 s until the stream delivers again. The Exclude / Include /
 * Abandon forms are sent with fetch (X-CSRF-Token from body[data-csrf]) and the table refreshed.
 *
 * For automated tests: #monitor[data-mode] = "stream" | "polling" | "stopped", and
 * #monitor[data-updates] counts the snapshots rendered.
 * Plain ES2020, no inline styles or handlers (CSP).
 */
"use strict";

(function () {
  const root = document.getElementById("monitor");
  const rows = document.getElementById("monitor-rows");
  const status = document.getElementById("monitor-status");
  if (!root || !rows) return;
  const csrf = document.body.dataset.csrf || "";
  const POLL_MS = 3000;
  let pollTimer = null;
  let updates = 0;

  function setStatus(mode, text) {
    root.dataset.mode = mode;
    if (status) status.textContent = text;
  }

  function duration(seconds) {
    if (seconds === null || seconds === undefined) return "—";
    const h = Math.floor(seconds / 3600);
    const m = Math.floor((seconds % 3600) / 60);
    const s = seconds % 60;
    const mm = h > 0 ? String(m).padStart(2, "0") : String(m);
    return (h > 0 ? h + ":" : "") + mm + ":" + String(s).padStart(2, "0");
  }

  function cell(tr, text, numeric) {
    const td = document.createElement("td");
    td.textContent = text;
    if (numeric) td.className = "num";
    tr.appendChild(td);
  }

  /** The participant's id: shortened with an ellipsis in a column of its own width; the whole
   * value on hover (title) and, for the keyboard, on focus (the cell wraps it then). */
  function participantCell(tr, id) {
    const td = document.createElement("td");
    td.className = "participant-cell";
    const span = document.createElement("span");
    span.className = "participant-id";
    span.tabIndex = 0;
    span.title = id;
    span.textContent = id;
    td.appendChild(span);
    tr.appendChild(td);
  }

  function actionForm(row, action, label) {
    const form = document.createElement("form");
    form.method = "post";
    form.action = "/dashboard/sessions/" + row.id + "/" + action;
    form.className = "session-action";
    if (action === "abandon") form.dataset.confirm = "abandon";
    const token = document.createElement("input");
    token.type = "hidden";
    token.name = "csrf_token";
    token.value = csrf;
    const button = document.createElement("button");
    button.type = "submit";
    button.textContent = label;
    form.append(token, button);
    return form;
  }

  // The robot in the loop (docs/robot.md): a flag when it is late or offline, and a plain form
  // (not sent with fetch: its reply is a page showing the new key once) that makes a robot key.
  const ROBOT_STUCK = ["late", "offline"];

  // A new access link for a participant who cannot resume in a new browser (docs/prolific.md):
  // a plain form too, its reply shows the link once.
  const LINKABLE = ["created", "running", "finished"];

  function accessLinkAction(actions, row) {
    if (!LINKABLE.includes(row.status)) return;
    const form = actionForm(row, "access-link", "New link");
    form.className = "access-link-action";
    actions.appendChild(form);
  }

  function robotActions(actions, row) {
    if (ROBOT_STUCK.includes(row.robot)) {
      const flag = document.createElement("span");
      flag.className = "robot-flag";
      flag.textContent = "robot " + row.robot;
      actions.appendChild(flag);
    }
    const form = actionForm(row, "robot-key", "Robot key");
    form.className = "robot-key-action";
    actions.appendChild(form);
  }

  function renderRow(row) {
    const tr = document.createElement("tr");
    tr.dataset.session = String(row.id);
    tr.className = "status-" + row.status + (row.idle ? " idle" : "") + (row.excluded ? " excluded" : "") +
      (ROBOT_STUCK.includes(row.robot) ? " robot-stuck" : "") + (row.replay_diverged_at != null ? " diverged" : "");
    participantCell(tr, row.participant);
    cell(tr, row.algorithm);
    cell(tr, row.status);
    cell(tr, String(row.episode), true);
    cell(tr, String(row.steps), true);
    cell(tr, String(row.questions_answered), true);
    cell(tr, String(row.deaths), true);
    cell(tr, String(row.misses), true);
    cell(tr, duration(row.active_seconds), true);
    cell(tr, row.idle_seconds === null ? "—" : duration(row.idle_seconds) + " ago");
    cell(tr, row.idle ? "idle" : "");
    cell(tr, [
      row.excluded ? "excluded" : "",
      row.quality_flag ? "flagged: " + row.quality_flag : "",
      // A rebuild on another machine did not reproduce this answer's question (docs/architecture.md).
      row.replay_diverged_at != null ? "replay diverged at Q" + row.replay_diverged_at : "",
    ].filter(Boolean).join("; "));
    const actions = document.createElement("td");
    actions.className = "row-actions";
    const replay = document.createElement("a");
    replay.href = "/dashboard/sessions/" + row.id + "/replay";
    replay.textContent = "Replay";
    actions.appendChild(replay);
    actions.appendChild(actionForm(row, row.excluded ? "include" : "exclude", row.excluded ? "Include" : "Exclude"));
    if (row.status === "created" || row.status === "running") actions.appendChild(actionForm(row, "abandon", "Abandon"));
    accessLinkAction(actions, row);
    robotActions(actions, row);
    tr.appendChild(actions);
    return tr;
  }

  function render(snapshot) {
    const fragment = document.createDocumentFragment();
    if (snapshot.sessions.length === 0) {
      const tr = document.createElement("tr");
      tr.className = "empty";
      const td = document.createElement("td");
      td.colSpan = 13;
      td.textContent = "No session yet.";
      tr.appendChild(td);
      fragment.appendChild(tr);
    }
    for (const row of snapshot.sessions) fragment.appendChild(renderRow(row));
    rows.replaceChildren(fragment);
    updates += 1;
    root.dataset.updates = String(updates);
  }

  function time(snapshot) {
    return String(snapshot.generated_at || "").slice(11, 19) + " UTC";
  }

  // ---- polling fallback ------------------------------------------------------------------------

  // Fetches one snapshot and renders it; false if that failed.
  async function refresh() {
    try {
      const response = await fetch(root.dataset.pollUrl, { headers: { Accept: "application/json" } });
      if (response.status === 401) {
        stopPolling();
        setStatus("stopped", "Logged out: reload the page to log in again.");
        return false;
      }
      if (!response.ok) throw new Error("HTTP " + response.status);
      const snapshot = await response.json();
      render(snapshot);
      return snapshot;
    } catch (error) {
      return false;
    }
  }

  async function poll() {
    const snapshot = await refresh();
    if (pollTimer === null) return;
    setStatus("polling", snapshot ? "updated " + time(snapshot) + " (polling)" : "connection problem; retrying…");
  }

  function startPolling() {
    if (pollTimer !== null) return;
    poll();
    pollTimer = window.setInterval(poll, POLL_MS);
  }

  function stopPolling() {
    if (pollTimer === null) return;
    window.clearInterval(pollTimer);
    pollTimer = null;
  }

  // ---- stream ----------------------------------------------------------------------------------

  function startStream() {
    if (typeof window.EventSource !== "function") {
      startPolling();
      return;
    }
    const source = new EventSource(root.dataset.streamUrl);
    source.addEventListener("message", (event) => {
      stopPolling();
      const snapshot = JSON.parse(event.data);
      render(snapshot);
      setStatus("stream", "live · " + time(snapshot));
    });
    // On an error the browser retries by itself (unless it closed the source): poll meanwhile.
    source.addEventListener("error", () => startPolling());
  }

  // ---- session actions ------------------------------------------------------------------------

  rows.addEventListener("submit", async (event) => {
    const form = event.target;
    if (!(form instanceof HTMLFormElement) || !form.classList.contains("session-action")) return;
    event.preventDefault();
    if (form.dataset.confirm === "abandon" && !window.confirm("Abandon this session? Its participant can answer no more.")) {
      return;
    }
    try {
      const response = await fetch(form.action, {
        method: "POST",
        headers: { Accept: "application/json", "X-CSRF-Token": csrf },
        credentials: "same-origin",
      });
      if (!response.ok) {
        const body = await response.json().catch(() => ({}));
        window.alert(body.detail || "The action failed (HTTP " + response.status + ").");
      }
    } catch (error) {
      window.alert("The action failed: " + error);
    }
    refresh();
  });

  setStatus("stream", status ? status.textContent : "");
  startStream();
})();
