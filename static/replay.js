/* Replay of a participant session (dashboard): the grid, frame by frame, with the agent's policy.
 * Data: GET data-timeline-url (session, grid, frames) and GET data-policy-url?answers=N.
 * Keys: ← / → step, Home / End, Space play / pause. No inline script or style (CSP). */
"use strict";

(function () {
  const root = document.getElementById("replay");
  if (!root) return;

  // The grid's vocabulary and SVG helpers (static/grid.js, loaded first).
  const { CELL, GOAL, DELTAS, svg, centre, kindName, clearLayer: clear } = window.JpalGrid;
  const PAD = 10;
  const TYPE_LABELS = {
    query_served: "question",
    answer: "answer",
    answer_refused: "refused answer",
    step: "move",
    episode_end: "episode end",
    greedy_check: "greedy check",
    finished: "finished",
  };

  const $ = (id) => document.getElementById(id);
  const el = {
    grid: $("replay-grid"), range: $("replay-range"), position: $("replay-position"), error: $("replay-error"),
    play: $("replay-play"), prev: $("replay-prev"), next: $("replay-next"), first: $("replay-first"),
    last: $("replay-last"), speed: $("replay-speed"), mode: $("replay-policy-mode"), log: $("replay-log"),
    type: $("frame-type"), time: $("frame-time"), text: $("frame-text"), episode: $("frame-episode"),
    agent: $("frame-agent"), response: $("frame-response"), agreed: $("frame-agreed"), policy: $("frame-policy"),
  };
  const S = { frames: [], index: 0, timer: null, policies: new Map(), pending: new Set(), layers: {}, logItems: [] };

  // ---- drawing the grid ------------------------------------------------------------------------

  /** An arrow from near the centre of `pos` towards `action`, `length` cells long. */
  function arrow(layer, pos, action, cls, length, label) {
    const [dr, dc] = DELTAS[action];
    const [cx, cy] = centre(pos);
    const from = CELL * 0.14;
    const tip = from + CELL * length;
    const head = Math.min(CELL * 0.2, CELL * length * 0.6);
    const half = head * 0.6;
    const bx = cx + dc * (tip - head);
    const by = cy + dr * (tip - head);
    const g = svg("g", { class: "mark " + cls }, layer);
    svg("line", { x1: cx + dc * from, y1: cy + dr * from, x2: bx, y2: by, class: "mark-shaft" }, g);
    const points = `${cx + dc * tip},${cy + dr * tip} ${bx - dr * half},${by + dc * half} ${bx + dr * half},${by - dc * half}`;
    svg("polygon", { points, class: "mark-head" }, g);
    if (label) {
      const t = svg("text", { x: cx + dc * (tip + 12) - dr * 22, y: cy + dr * (tip + 12) + dc * 22 + 8, class: "mark-label" }, g);
      t.textContent = label;
    }
    return g;
  }

  function buildGrid(grid) {
    clear(el.grid);
    el.grid.setAttribute("viewBox", `${-PAD} ${-PAD} ${grid.cols * CELL + 2 * PAD} ${grid.rows * CELL + 2 * PAD}`);
    const terrain = svg("g", { class: "terrain" }, el.grid);
    for (let r = 0; r < grid.rows; r++) {
      for (let c = 0; c < grid.cols; c++) {
        const kind = grid.cells[r][c];
        svg("rect", { x: c * CELL, y: r * CELL, width: CELL, height: CELL, class: "cell cell-" + kindName(kind) }, terrain);
        if (kind === GOAL) {
          const t = svg("text", { x: c * CELL + CELL / 2, y: r * CELL + CELL * 0.66, class: "goal-text" }, terrain);
          t.textContent = "G";
        }
      }
    }
    for (const name of ["heat", "policy", "marks", "agent"]) S.layers[name] = svg("g", { class: "layer-" + name }, el.grid);
  }

  // ---- drawing one frame -----------------------------------------------------------------------

  function drawQuery(query, layer) {
    if (!query || query.kind === "episode_gate" || !query.position) return;
    if (query.after_the_fact) {
      svg("rect", {
        x: query.position[1] * CELL + 6, y: query.position[0] * CELL + 6, width: CELL - 12, height: CELL - 12,
        rx: 10, class: "earlier-marker",
      }, layer);
    }
    if (query.kind === "hypothetical") {
      arrow(layer, query.position, query.action.action, "mark-hypothetical", 0.72, "?");
      return;
    }
    arrow(layer, query.position, query.first.action, "mark-first", 0.72, "1");
    arrow(layer, query.position, query.second.action, "mark-second", 0.72, "2");
  }

  function drawAgent(frame) {
    const layer = S.layers.agent;
    clear(layer);
    const [cx, cy] = centre(frame.agent);
    const drowned = frame.death || (frame.type === "episode_end" && frame.detail.drowned);
    const g = svg("g", { class: "agent" + (drowned ? " agent-drowned" : ""), transform: `translate(${cx} ${cy})` }, layer);
    if (drowned) svg("circle", { r: CELL * 0.44, class: "splash" }, g);
    svg("circle", { r: CELL * 0.26, class: "agent-dot" }, g);
    const t = svg("text", { y: CELL * 0.09, class: "agent-text" }, g);
    t.textContent = "A";
  }

  function drawMarks(frame) {
    const layer = S.layers.marks;
    clear(layer);
    if (frame.type === "step") {
      const [cx, cy] = centre(frame.detail.from);
      svg("circle", { cx, cy, r: CELL * 0.2, class: "ghost" }, layer);
      arrow(layer, frame.detail.from, frame.detail.action, "mark-move", 0.6);
    } else {
      drawQuery(frame.query, layer);
    }
  }

  function drawPolicy() {
    clear(S.layers.policy);
    clear(S.layers.heat);
    const frame = S.frames[S.index];
    const mode = el.mode.value;
    const policy = frame && S.policies.get(frame.answers);
    if (!policy || mode === "off") return;
    for (const cell of policy.cells) {
      const best = cell.probabilities[cell.best];
      if (mode === "heat") {
        svg("rect", {
          x: cell.position[1] * CELL, y: cell.position[0] * CELL, width: CELL, height: CELL,
          class: "heat", "fill-opacity": (0.15 + 0.65 * best).toFixed(3),
        }, S.layers.heat);
      }
      if (mode === "arrows") {
        cell.probabilities.forEach((p, action) => {
          if (p >= 0.02) arrow(S.layers.policy, cell.position, action, action === cell.best ? "policy policy-best" : "policy", 0.34 * p);
        });
      } else {
        arrow(S.layers.policy, cell.position, cell.best, "policy policy-best", 0.3);
      }
    }
  }

  function showFacts(frame) {
    el.type.textContent = TYPE_LABELS[frame.type] || frame.type;
    el.type.className = "frame-type frame-" + frame.type + (frame.death ? " frame-death" : "");
    el.time.textContent = frame.time;
    el.time.setAttribute("datetime", frame.time);
    el.text.textContent = frame.text;
    el.episode.textContent = frame.episode ? String(frame.episode) : "–";
    el.agent.textContent = `row ${frame.agent[0]}, column ${frame.agent[1]}` + (frame.death ? " (drowned)" : "");
    const answered = frame.type === "answer" || frame.type === "answer_refused";
    el.response.textContent = answered ? `${frame.detail.response_ms} ms` : "–";
    el.agreed.textContent = answered ? (frame.detail.agreed ? "agrees" : "disagrees") + " with the simulated human" : "–";
    const policy = S.policies.get(frame.answers);
    // Past left_record_at the policy is this machine's re-computation, not the recorded agent's
    // (another machine signature: app/services/data/replay.py).
    const offRecord = policy && policy.recomputed ? ` (re-computed: left the record at answer ${policy.left_record_at})` : "";
    el.policy.textContent = `${frame.answers} answers` + (policy ? offRecord : " (loading…)");
  }

  function show(index) {
    if (!S.frames.length) return;
    S.index = Math.max(0, Math.min(S.frames.length - 1, index));
    const frame = S.frames[S.index];
    el.range.value = String(S.index);
    el.position.textContent = `${S.index + 1} / ${S.frames.length}`;
    root.dataset.frame = String(S.index);
    showFacts(frame);
    drawMarks(frame);
    drawAgent(frame);
    drawPolicy();
    markLog();
    requestPolicy(frame.answers);
  }

  // ---- policy requests -------------------------------------------------------------------------

  function requestPolicy(answers) {
    if (S.policies.has(answers) || S.pending.has(answers)) return;
    S.pending.add(answers);
    fetch(`${root.dataset.policyUrl}?answers=${answers}`, { headers: { Accept: "application/json" } })
      .then((response) => (response.ok ? response.json() : Promise.reject(new Error(`policy: ${response.status}`))))
      .then((policy) => {
        S.policies.set(answers, policy);
        const frame = S.frames[S.index];
        if (frame && frame.answers === answers) {
          root.dataset.policyAnswers = String(answers);
          drawPolicy();
          showFacts(frame);
        }
      })
      .catch((error) => showError(error.message))
      .finally(() => S.pending.delete(answers));
  }

  // ---- timeline list, playing, keys ------------------------------------------------------------

  function buildLog() {
    clear(el.log);
    S.logItems = S.frames.map((frame) => {
      const item = document.createElement("li");
      item.className = "log-item log-" + frame.type + (frame.death ? " log-death" : "");
      const button = document.createElement("button");
      button.type = "button";
      button.textContent = `${frame.seq}  ${frame.time.slice(11, 23)}  ${frame.text}`;
      button.addEventListener("click", () => { stop(); show(frame.index); });
      item.appendChild(button);
      el.log.appendChild(item);
      return item;
    });
  }

  function markLog() {
    const current = el.log.querySelector(".current");
    if (current) { current.classList.remove("current"); current.removeAttribute("aria-current"); }
    const item = S.logItems[S.index];
    if (!item) return;
    item.classList.add("current");
    item.setAttribute("aria-current", "step");
    const top = item.offsetTop;
    if (top < el.log.scrollTop || top + item.offsetHeight > el.log.scrollTop + el.log.clientHeight) {
      el.log.scrollTop = top - el.log.clientHeight / 2;
    }
  }

  function stop() {
    if (S.timer !== null) clearInterval(S.timer);
    S.timer = null;
    el.play.textContent = "Play";
    el.play.setAttribute("aria-pressed", "false");
  }

  function play() {
    if (S.index >= S.frames.length - 1) show(0);
    S.timer = setInterval(() => {
      if (S.index >= S.frames.length - 1) stop();
      else show(S.index + 1);
    }, Number(el.speed.value));
    el.play.textContent = "Pause";
    el.play.setAttribute("aria-pressed", "true");
  }

  function toggle() {
    if (S.timer === null) play();
    else stop();
  }

  function onKey(event) {
    const tag = event.target && event.target.tagName;
    if (tag === "SELECT" || tag === "TEXTAREA" || tag === "INPUT") return; // the range handles its own keys
    const moves = { ArrowLeft: S.index - 1, ArrowRight: S.index + 1, Home: 0, End: S.frames.length - 1 };
    if (event.key in moves) {
      event.preventDefault();
      stop();
      show(moves[event.key]);
    } else if (event.key === " " && tag !== "BUTTON") {
      event.preventDefault();
      toggle();
    }
  }

  function showError(text) {
    el.error.textContent = text;
    el.error.hidden = false;
  }

  // "Show me!" (docs/robot.md): the learned greedy walk, animated; the session's robot drives it too.
  async function showMe() {
    stop();
    const response = await fetch(`/dashboard/sessions/${root.dataset.sessionId}/show-me`, {
      method: "POST", headers: { Accept: "application/json", "X-CSRF-Token": document.body.dataset.csrf || "" },
    });
    if (!response.ok) { showError(`Show me! failed (${response.status}).`); return; }
    const { moves } = await response.json();
    root.dataset.showMe = "moving";
    for (const move of moves) {
      drawAgent({ agent: move.to, death: false, type: "step", detail: {} });
      await new Promise((resolve) => setTimeout(resolve, 300));
    }
    $("show-me-status").textContent = `The learned walk: ${moves.length} moves.`;
    root.dataset.showMe = "done";
  }

  function wire() {
    if ($("replay-show-me")) $("replay-show-me").addEventListener("click", showMe);
    el.range.addEventListener("input", () => { stop(); show(Number(el.range.value)); });
    el.prev.addEventListener("click", () => { stop(); show(S.index - 1); });
    el.next.addEventListener("click", () => { stop(); show(S.index + 1); });
    el.first.addEventListener("click", () => { stop(); show(0); });
    el.last.addEventListener("click", () => { stop(); show(S.frames.length - 1); });
    el.play.addEventListener("click", toggle);
    el.speed.addEventListener("change", () => { if (S.timer !== null) { stop(); play(); } });
    el.mode.addEventListener("change", drawPolicy);
    document.addEventListener("keydown", onKey);
  }

  fetch(root.dataset.timelineUrl, { headers: { Accept: "application/json" } })
    .then((response) => (response.ok ? response.json() : Promise.reject(new Error(`timeline: ${response.status}`))))
    .then((timeline) => {
      S.frames = timeline.frames;
      buildGrid(timeline.grid);
      buildLog();
      el.range.max = String(Math.max(0, S.frames.length - 1));
      el.range.disabled = S.frames.length === 0;
      wire();
      show(0);
      root.dataset.ready = "1";
    })
    .catch((error) => showError(`Could not load the replay (${error.message}).`));
})();
