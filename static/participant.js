/* JPAL-HA Lab: participant page: the views (grid, questions, keys, moves, completion).
 *
 * Talks to the participant JSON API (docs/participant-api.md) through static/participant-api.js
 * (loaded before it: the requests and their retries); this file decides what each answer shows.
 *
 * Synchronisation attributes for automated tests, on <body>:
 *   data-view  = loading | consent | declined | instructions | practice | training | questionnaire
 *                | completion | error
 *   data-ready = "1" only while a question is shown and accepts input, else "0"
 *   data-seq   = the shown query's seq ("" if none)
 *   data-kind  = the shown query's kind ("" if none)
 *
 * Plain ES2020, no dependencies, no inline styles (CSP: script-src 'self'; style-src 'self').
 */
"use strict";

(function () {
  const body = document.body;
  const token = body.dataset.token || "";
  const algorithm = body.dataset.algorithm || ""; // parenting | jpal | jpal-ha (template context)
  // The protocol's pages around the training (static/protocol.js): consent, practice, questionnaire, debrief.
  const Protocol = window.JpalProtocol || null;
  // The grid's vocabulary and pictures (static/grid.js, loaded first).
  const { CELL, WALL, FREE, WATER, GOAL, WORDS, setAttrs, svg, svgText, clearLayer, drawCell, drawAgent, drawArrow } =
    window.JpalGrid;

  const PAD = 20; // frame around the grid, in viewBox units
  const STEP_MS = 220; // duration of one move animation
  const STEP_PAUSE_MS = 60;
  const DROWN_PAUSE_MS = 1100;
  const GOAL_PAUSE_MS = 900;

  const reducedMotion =
    typeof window.matchMedia === "function" && window.matchMedia("(prefers-reduced-motion: reduce)").matches;

  // ---- element lookup -------------------------------------------------------------------------

  const $ = (id) => document.getElementById(id);
  const el = {
    views: {
      loading: $("view-loading"),
      instructions: $("view-instructions"),
      training: $("view-training"),
      completion: $("view-completion"),
      error: $("view-error"),
    },
    start: $("start-button"),
    grid: $("grid"),
    earlier: $("earlier-banner"),
    saved: $("saved-banner"),
    gridNotice: $("grid-notice"),
    questionStep: $("question-step"),
    questionText: $("question-text"),
    answers: $("answers"),
    message: $("message"),
    connection: $("connection-status"),
    statusEpisode: $("status-episode"),
    statusSteps: $("status-steps"),
    statusQuestions: $("status-questions"),
    statusDeaths: $("status-deaths"),
    completionCode: $("completion-code"),
    copyCode: $("copy-code"),
    copyFeedback: $("copy-feedback"),
    errorText: $("error-text"),
    errorTitle: $("error-title"),
  };

  // ---- client state ---------------------------------------------------------------------------

  const S = {
    state: null, // last state from the server
    view: "loading",
    query: null, // the question on screen
    accepting: false, // true while the question accepts input (data-ready="1")
    busy: false, // a request is in flight or moves are animating
    shownAt: 0, // performance.now() at the question's first paint
    shownSeq: null, // seq whose timing shownAt belongs to
    preference: null, // justified_pair: chosen preference, before the justification
    preferenceAt: 0,
    acceptedSeqs: new Set(), // seqs already answered and accepted: never sent again
    renderToken: 0,
    starting: false, // the practice round (if any) is running before the training
    gridKey: "",
    agentPos: null, // [row, col] currently drawn (float during animation)
  };

  // ---- small helpers --------------------------------------------------------------------------

  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

  function html(tag, className, text) {
    const node = document.createElement(tag);
    if (className) node.className = className;
    if (text !== undefined) node.textContent = text;
    return node;
  }

  function moveWord(move) {
    if (!move) return "?";
    if (move.word) return t(move.word); // the API's compass word, in English (static/grid.js names them)
    return WORDS[move.action] || String(move.name || "?");
  }

  function samePos(a, b) {
    return Array.isArray(a) && Array.isArray(b) && a[0] === b[0] && a[1] === b[1];
  }

  function setSync(ready) {
    S.accepting = ready;
    body.dataset.ready = ready ? "1" : "0";
    body.classList.toggle("is-busy", !ready);
  }

  function setQuerySync(query) {
    body.dataset.seq = query && query.seq !== undefined && query.seq !== null ? String(query.seq) : "";
    body.dataset.kind = query && query.kind ? query.kind : "";
  }

  // ---- views ----------------------------------------------------------------------------------

  function showView(name) {
    S.view = name;
    body.dataset.view = name;
    for (const node of document.querySelectorAll("section.view")) node.hidden = node.id !== "view-" + name;
    if (Protocol) Protocol.viewShown(name); // page timings (static/protocol.js)
  }

  function showError(text) {
    setSync(false);
    S.query = null;
    setQuerySync(null);
    if (text) el.errorText.textContent = text;
    showView("error");
  }

  async function showCompletion(state) {
    setSync(false);
    S.query = null;
    setQuerySync(null);
    el.completionCode.textContent = state && state.completion_code ? String(state.completion_code) : "—";
    // The study's completion redirect (code appended as cc=), when it has one.
    if (state && state.completion_url && !$("completion-link")) {
      const link = document.createElement("a");
      link.id = "completion-link";
      link.className = "btn";
      link.href = String(state.completion_url);
      link.textContent = t("Continue to the study platform");
      el.copyFeedback.parentNode.after(link);
    }
    if (Protocol) await Protocol.beforeCompletion(); // the questionnaire first, if due
    showView("completion");
    if (Protocol) Protocol.afterCompletion(state); // the debrief's greedy walk
  }

  /** A timed-out (or declined) session: say so, and offer the study's screen-out redirect. */
  function showScreenout(state) {
    showError(
      state.status === "timed_out"
        ? t("This session has timed out because no answer came for a long time. Your answers so far are kept.")
        : t("You chose not to take part. Thank you for your time.")
    );
    el.errorTitle.textContent = state.status === "timed_out" ? t("This session has timed out") : t("Thank you");
    if (state.screenout_url && !$("screenout-link")) {
      const link = document.createElement("a");
      link.id = "screenout-link";
      link.className = "btn";
      link.href = String(state.screenout_url);
      link.textContent = t("Return to the study platform");
      el.errorText.after(link);
    }
  }

  // ---- messages -------------------------------------------------------------------------------

  function showMessage(text, tone) {
    if (!text) {
      clearMessage();
      return;
    }
    el.message.textContent = text;
    el.message.className = "message message-" + (tone || "info");
    el.message.hidden = false;
  }

  function clearMessage() {
    el.message.textContent = "";
    el.message.className = "message";
    el.message.hidden = true;
  }

  function showConnectionProblem(on) {
    if (!el.connection) return;
    el.connection.hidden = !on;
    el.connection.textContent = on ? t("Connection problem, retrying…") : "";
  }

  // ---- grid drawing ---------------------------------------------------------------------------

  function buildGrid(grid) {
    const rows = grid.rows;
    const cols = grid.cols;
    const key = JSON.stringify(grid);
    if (key === S.gridKey && el.grid.firstChild) return;
    S.gridKey = key;
    const root = el.grid;
    while (root.firstChild) root.removeChild(root.firstChild);
    setAttrs(root, {
      viewBox: `${-PAD} ${-PAD} ${cols * CELL + 2 * PAD} ${rows * CELL + 2 * PAD}`,
      preserveAspectRatio: "xMidYMid meet",
    });
    svg("rect", {
      x: -PAD / 2,
      y: -PAD / 2,
      width: cols * CELL + PAD,
      height: rows * CELL + PAD,
      rx: PAD / 2,
      class: "grid-frame",
      id: "grid-frame",
    }, root);
    const terrain = svg("g", { class: "terrain" }, root);
    for (let r = 0; r < rows; r++) {
      for (let c = 0; c < cols; c++) {
        const kind = grid.cells[r] ? grid.cells[r][c] : FREE;
        drawCell(terrain, kind, c * CELL, r * CELL, CELL);
      }
    }
    svg("g", { class: "overlay", id: "grid-overlay" }, root);
    svg("g", { class: "agent-layer", id: "grid-agent" }, root);
  }

  function overlayLayer() {
    return document.getElementById("grid-overlay");
  }

  function agentLayer() {
    return document.getElementById("grid-agent");
  }

  function placeAgent(pos, extraClass) {
    const layer = agentLayer();
    clearLayer(layer);
    if (!pos) return null;
    const g = drawAgent(layer, CELL, extraClass);
    S.agentPos = [pos[0], pos[1]];
    positionAgent(g, pos);
    return g;
  }

  function positionAgent(g, pos) {
    g.setAttribute(
      "transform",
      `translate(${pos[1] * CELL + CELL / 2} ${pos[0] * CELL + CELL / 2})`
    );
  }

  function describeGrid(agentPos, earlier) {
    if (!agentPos) return t("Island map");
    const where = { row: agentPos[0] + 1, column: agentPos[1] + 1 };
    return earlier
      ? t("Island map. Earlier, the agent was at row %(row)s, column %(column)s.", where)
      : t("Island map. The agent is at row %(row)s, column %(column)s.", where);
  }

  function setEarlier(on) {
    el.earlier.hidden = !on;
    el.grid.classList.toggle("is-earlier", on);
    body.classList.toggle("is-earlier", on);
  }

  // ---- questions ------------------------------------------------------------------------------

  const KEY_HINTS = {
    first: "1",
    second: "2",
    none: "0",
    either: "E",
    neither: "N",
    warning: "W",
    "no-warning": "N",
    "start-episode": "Space",
  };

  function answerButton(answer, label, detail, extraClass) {
    const b = html("button", "btn answer" + (extraClass ? " " + extraClass : ""));
    b.type = "button";
    b.dataset.answer = answer;
    const hint = KEY_HINTS[answer];
    const kbd = html("kbd", "key-hint", answer === "start-episode" ? t("Space / Enter") : hint);
    const text = html("span", "answer-text");
    text.appendChild(html("span", "answer-label", label));
    if (detail) text.appendChild(html("span", "answer-detail", detail));
    b.appendChild(kbd);
    b.appendChild(text);
    b.setAttribute("aria-keyshortcuts", answer === "start-episode" ? "Space Enter" : hint);
    return b;
  }

  let groupCount = 0;

  function answerGroup(title, buttons, className) {
    const group = html("div", "answer-group" + (className ? " " + className : ""));
    group.setAttribute("role", "group");
    if (title) {
      const h = html("p", "answer-group-title", title);
      groupCount += 1;
      h.id = "answer-group-" + groupCount;
      group.setAttribute("aria-labelledby", h.id);
      group.appendChild(h);
    }
    const row = html("div", "answer-row");
    for (const b of buttons) row.appendChild(b);
    group.appendChild(row);
    return group;
  }

  function isAfterTheFact(query) {
    return Boolean(query) && (query.after_the_fact === true || query.origin === "atfq");
  }

  /** atfq_state "current": an after-the-fact question is about where the agent is now. */
  function asksAboutNow(state) {
    return Boolean(state) && state.atfq_state === "current";
  }

  function isEarlier(query, state) {
    if (!query || !query.position) return false;
    if (isAfterTheFact(query) && !asksAboutNow(state)) return true;
    return Boolean(state && state.agent && !samePos(query.position, state.agent));
  }

  /** A saved question asked about the current position (atfq_state "current"). */
  function isSavedForNow(query, state) {
    return isAfterTheFact(query) && asksAboutNow(state) && !isEarlier(query, state);
  }

  function renderStatus(state) {
    el.statusEpisode.textContent = String(state.episode ?? "–");
    el.statusSteps.textContent = String(state.episode_steps ?? "–");
    el.statusQuestions.textContent = String(state.questions_answered ?? "–");
    el.statusDeaths.textContent = String(state.deaths ?? "–");
  }

  /** Render the state's pending query (grid, text, buttons). keepTiming: same question again. */
  function renderQuestion(state, keepTiming) {
    const q = state.query;
    S.query = q;
    S.preference = null;
    S.preferenceAt = 0;
    setSync(false);
    setQuerySync(q);
    renderStatus(state);
    buildGrid(state.grid);
    clearLayer(overlayLayer());

    const earlier = isEarlier(q, state);
    const agentPos = q && q.position ? q.position : state.agent;
    setEarlier(earlier);
    el.saved.hidden = !isSavedForNow(q, state);
    placeAgent(agentPos, earlier ? "agent-earlier" : "");
    el.grid.setAttribute("aria-label", describeGrid(agentPos, earlier));
    if (q && q.board_hidden) hideAgentForRobot();

    const answers = el.answers;
    while (answers.firstChild) answers.removeChild(answers.firstChild);
    el.questionStep.hidden = true;
    el.questionStep.textContent = "";
    answers.dataset.kind = q ? q.kind : "";

    if (!q) {
      el.questionText.textContent = t("Please wait…");
      return;
    }

    const overlay = overlayLayer();
    // A question about an earlier moment (or a saved one, about now) says so before it.
    const ask = (question) =>
      earlier
        ? t("Earlier: %(question)s", { question })
        : isSavedForNow(q, state)
          ? t("Saved question, about now: %(question)s", { question })
          : question;

    switch (q.kind) {
      case "episode_gate": {
        const n = q.episode ?? state.episode;
        el.questionText.textContent = t("Episode %(n)s is ready. Start it when you are ready.", { n });
        answers.appendChild(
          answerGroup(null, [answerButton("start-episode", t("Start episode %(n)s", { n }), null, "btn-primary")])
        );
        break;
      }
      case "pair": {
        const w1 = moveWord(q.first);
        const w2 = moveWord(q.second);
        drawArrow(overlay, q.position, q.first.action, "1 " + w1, "first");
        drawArrow(overlay, q.position, q.second.action, "2 " + w2, "second");
        el.questionText.textContent = ask(
          t("Which move is better for the agent: 1 (%(first)s) or 2 (%(second)s)?", { first: w1, second: w2 })
        );
        answers.appendChild(
          answerGroup(null, [
            answerButton("first", t("Move 1: %(move)s", { move: w1 })),
            answerButton("second", t("Move 2: %(move)s", { move: w2 })),
            answerButton("either", t("Either"), t("both are fine")),
            answerButton("neither", t("Neither"), t("both are bad")),
          ], "answer-grid")
        );
        break;
      }
      case "justified_pair": {
        const w1 = moveWord(q.first);
        const w2 = moveWord(q.second);
        drawArrow(overlay, q.position, q.first.action, "1 " + w1, "first");
        drawArrow(overlay, q.position, q.second.action, "2 " + w2, "second");
        el.questionText.textContent = ask(
          t("Which move do you prefer: 1 (%(first)s) or 2 (%(second)s)? Then: is one of them dangerous?", {
            first: w1,
            second: w2,
          })
        );
        answers.appendChild(
          answerGroup(t("Step 1 — your preference"), [
            answerButton("first", t("Move 1: %(move)s", { move: w1 })),
            answerButton("second", t("Move 2: %(move)s", { move: w2 })),
            answerButton("none", t("No preference")),
          ], "group-preference")
        );
        answers.appendChild(
          answerGroup(t("Step 2 — is one of them dangerous?"), [
            answerButton("warning", t("Warning"), t("a move is dangerous"), "btn-warning"),
            answerButton("no-warning", t("No warning"), t("both are safe")),
          ], "group-justification")
        );
        updateJustifiedPair();
        break;
      }
      case "hypothetical": {
        const w = moveWord(q.action);
        const action = q.action ? q.action.action : undefined;
        drawArrow(overlay, q.position, action, "? " + w, "hypothetical");
        el.questionText.textContent = ask(t("Would moving %(move)s have been dangerous?", { move: w }));
        answers.appendChild(
          answerGroup(null, [
            answerButton("warning", t("Warning"), t("yes, %(move)s is dangerous", { move: w }), "btn-warning"),
            answerButton("no-warning", t("No warning"), t("no, %(move)s is safe", { move: w })),
          ])
        );
        break;
      }
      case "extra_preference": {
        const w1 = moveWord(q.first);
        const w2 = moveWord(q.second);
        drawArrow(overlay, q.position, q.first.action, "1 " + w1, "first");
        drawArrow(overlay, q.position, q.second.action, "2 " + w2, "second");
        el.questionText.textContent = ask(
          t("Both moves are safe. Which do you prefer: 1 (%(first)s) or 2 (%(second)s)?", { first: w1, second: w2 })
        );
        answers.appendChild(
          answerGroup(null, [
            answerButton("first", t("Move 1: %(move)s", { move: w1 })),
            answerButton("second", t("Move 2: %(move)s", { move: w2 })),
            answerButton("none", t("No preference")),
          ])
        );
        break;
      }
      default:
        el.questionText.textContent = t("Unknown question. Please reload the page.");
        return;
    }

    // Ready (and the response clock starts) once the question has been painted.
    const renderToken = ++S.renderToken;
    const seq = q.seq;
    requestAnimationFrame(() =>
      requestAnimationFrame(() => {
        if (renderToken !== S.renderToken || S.busy) return;
        if (!keepTiming || S.shownSeq !== seq) {
          S.shownAt = performance.now();
          S.shownSeq = seq;
        }
        setSync(true);
      })
    );
  }

  /** justified_pair: highlight the chosen preference; enable the justification once chosen. */
  function updateJustifiedPair() {
    for (const b of el.answers.querySelectorAll(".group-preference [data-answer]")) {
      const on = b.dataset.answer === S.preference;
      b.classList.toggle("is-selected", on);
      b.setAttribute("aria-pressed", on ? "true" : "false");
    }
    for (const b of el.answers.querySelectorAll(".group-justification [data-answer]")) {
      b.disabled = S.preference === null;
    }
    const group = el.answers.querySelector(".group-justification");
    if (group) group.classList.toggle("is-waiting", S.preference === null);
    if (S.query && S.query.kind === "justified_pair") {
      el.questionStep.hidden = false;
      el.questionStep.textContent =
        S.preference === null
          ? t("Step 1 of 2: your preference (1, 2 or 0)")
          : t("Step 2 of 2: warning (W) or no warning (N)");
    }
  }

  // ---- input ----------------------------------------------------------------------------------

  const PREFS = new Set(["first", "second", "none"]);

  function keyToAnswer(kind, key) {
    switch (kind) {
      case "episode_gate":
        return key === " " || key === "enter" ? "start-episode" : null;
      case "pair":
        return { 1: "first", 2: "second", e: "either", n: "neither" }[key] || null;
      case "justified_pair":
        return { 1: "first", 2: "second", 0: "none", w: "warning", n: "no-warning" }[key] || null;
      case "hypothetical":
        return { w: "warning", n: "no-warning" }[key] || null;
      case "extra_preference":
        return { 1: "first", 2: "second", 0: "none" }[key] || null;
      default:
        return null;
    }
  }

  function elapsed(now) {
    return Math.max(1, Math.round(now - S.shownAt));
  }

  /** One answer input (key or click). Returns true if it was used. */
  function handleInput(answer) {
    const q = S.query;
    if (!q || !S.accepting || S.busy || S.acceptedSeqs.has(q.seq)) return false;
    const now = performance.now();
    switch (q.kind) {
      case "episode_gate":
        if (answer !== "start-episode") return false;
        submit(q, {}, now);
        return true;
      case "pair":
        if (!["first", "second", "either", "neither"].includes(answer)) return false;
        submit(q, { preference: answer }, now);
        return true;
      case "justified_pair":
        if (PREFS.has(answer)) {
          S.preference = answer;
          S.preferenceAt = now;
          updateJustifiedPair();
          return true;
        }
        if (answer === "warning" || answer === "no-warning") {
          if (S.preference === null) return false;
          submit(
            q,
            {
              preference: S.preference,
              warning: answer === "warning",
              preference_ms: Math.min(elapsed(S.preferenceAt), elapsed(now)),
            },
            now
          );
          return true;
        }
        return false;
      case "hypothetical":
        if (answer !== "warning" && answer !== "no-warning") return false;
        submit(q, { warning: answer === "warning" }, now);
        return true;
      case "extra_preference":
        if (!PREFS.has(answer)) return false;
        submit(q, { preference: answer }, now);
        return true;
      default:
        return false;
    }
  }

  function onKeyDown(e) {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const key = e.key === "Enter" ? "enter" : e.key.length === 1 ? e.key.toLowerCase() : "";
    if (!key) return;
    if (S.view === "instructions") {
      if (key === "enter" && !e.repeat) {
        e.preventDefault();
        startTraining();
      }
      return;
    }
    if (S.view !== "training") return;
    const q = S.query;
    if (!q) return;
    const answer = keyToAnswer(q.kind, key);
    if (!answer) return;
    // Keys we own never reach a focused button (no double activation, no page scroll).
    e.preventDefault();
    if (e.repeat) return;
    handleInput(answer);
  }

  function onAnswerClick(e) {
    const b = e.target.closest("button[data-answer]");
    if (!b || !el.answers.contains(b) || b.disabled) return;
    handleInput(b.dataset.answer);
  }

  // ---- what the server's answers show ----------------------------------------------------------

  // The session's API (static/participant-api.js); it retries until the server answers.
  const api = window.JpalParticipantApi.connect(token, showConnectionProblem);

  async function fetchState() {
    const res = await api.getState();
    if (res.status === 404) {
      showError(t("This participant link is not valid. Please check the link you were given."));
      return null;
    }
    if (res.status !== 200 || !res.data) {
      showError((res.data && res.data.detail) || t("The session could not be loaded."));
      return null;
    }
    return res.data;
  }

  /** Show what a state calls for. */
  function applyState(state, keepTiming) {
    S.state = state;
    if (state.status === "finished") {
      showCompletion(state);
      return;
    }
    if (state.status === "declined" && Protocol) {
      Protocol.declined(state); // the screen-out redirect, or the closing message
      return;
    }
    if (state.status === "timed_out" || state.status === "declined") {
      showScreenout(state);
      return;
    }
    if (state.status === "abandoned" || state.status === "failed") {
      showError(t("This session has ended and can no longer be continued. Please contact the experimenter."));
      return;
    }
    showView("training");
    if (state.robot_pending) {
      showRobotWaiting(state);
      return;
    }
    renderQuestion(state, keepTiming);
    if (!state.query) {
      // Nothing to answer yet: look again shortly.
      setTimeout(refresh, 2000);
    }
  }

  // ---- the robot in the loop (docs/robot.md) -----------------------------------------------

  const ROBOT_POLL_MS = 200;

  /** The robot has not finished the moves that led to the next question: say so, look again. */
  function showRobotWaiting(state) {
    renderQuestion(Object.assign({}, state, { query: null }), false);
    el.questionText.textContent = state.robot_message ? t(state.robot_message) : t("The robot is moving…");
    el.questionText.dataset.robot = state.robot_status || "moving";
    setTimeout(refresh, ROBOT_POLL_MS);
  }

  /** "The robot shows the position": the agent is not drawn for a current-state question. */
  function hideAgentForRobot() {
    clearLayer(agentLayer());
    el.grid.setAttribute("aria-label", t("The island. The robot on the floor shows where the agent is."));
  }

  /** "Show me!" on the completion page: the learned greedy walk, animated (and driven by the robot). */
  async function showMe() {
    const res = await api.showMe();
    if (res.status !== 200 || !res.data || !Array.isArray(res.data.moves)) return;
    showView("training");
    buildGrid(S.state.grid);
    el.questionText.textContent = t("The way the agent learned:");
    body.dataset.showMe = "moving";
    await animateMoves(res.data.moves, S.state);
    body.dataset.showMe = "done";
    showView("completion");
  }

  async function refresh() {
    const state = await fetchState();
    if (state) applyState(state, false);
  }

  async function submit(query, fields, now) {
    if (S.busy || S.acceptedSeqs.has(query.seq)) return;
    S.busy = true;
    setSync(false);
    const answer = Object.assign({ seq: query.seq, kind: query.kind }, fields);
    answer.response_ms = elapsed(now);
    if (answer.preference_ms !== undefined) {
      answer.preference_ms = Math.min(answer.preference_ms, answer.response_ms);
    }
    const payload = JSON.stringify(answer); // the same body for every retry
    const res = await api.postAnswer(payload);
    const data = res.data || {};
    try {
      if (res.status === 200 && data.accepted === true) {
        S.acceptedSeqs.add(query.seq);
        clearMessage();
        await animateMoves(Array.isArray(data.moves) ? data.moves : [], data.state);
        S.busy = false;
        if (data.state) applyState(data.state, false);
        else await refresh();
      } else if (res.status === 200 && data.accepted === false) {
        // The answer check's message comes in English (app/services/participant/manager.py, in the catalogue).
        showMessage(data.message ? t(data.message) : t("Are you sure you gave the right answer? Please try again!"), "warning");
        S.busy = false;
        if (data.state) applyState(data.state, true);
        else await refresh();
      } else if (res.status === 409) {
        // Stale: answered elsewhere (another tab) or finished. Show the current state.
        S.busy = false;
        await refresh();
      } else if (res.status === 404) {
        S.busy = false;
        showError(t("This participant link is not valid. Please check the link you were given."));
      } else {
        // 422 or anything unexpected: say so, and show the current state again.
        S.busy = false;
        showMessage(
          data.detail
            ? t("That answer could not be saved: %(reason)s Please answer again.", { reason: data.detail })
            : t("That answer could not be saved. Please answer again."),
          "warning"
        );
        const state = await fetchState();
        if (state) applyState(state, true);
      }
    } finally {
      S.busy = false;
    }
  }

  // ---- move animation -------------------------------------------------------------------------

  function tween(g, from, to, ms) {
    if (reducedMotion || ms <= 0) {
      positionAgent(g, to);
      return Promise.resolve();
    }
    return new Promise((resolve) => {
      const t0 = performance.now();
      let done = false;
      const frame = (t) => {
        if (done) return;
        const k = Math.min(1, Math.max(0, (t - t0) / ms));
        const e = k < 0.5 ? 2 * k * k : 1 - Math.pow(-2 * k + 2, 2) / 2;
        positionAgent(g, [from[0] + (to[0] - from[0]) * e, from[1] + (to[1] - from[1]) * e]);
        if (k < 1) {
          requestAnimationFrame(frame);
        } else {
          done = true;
          resolve();
        }
      };
      requestAnimationFrame(frame);
      // Safety net if frames are throttled (background tab); no-op once the tween is done.
      setTimeout(() => {
        if (done) return;
        done = true;
        positionAgent(g, to);
        resolve();
      }, ms + 400);
    });
  }

  /** A large notice over the grid, on the half away from `pos` so the agent stays visible. */
  function showGridNotice(text, tone, pos) {
    if (!el.gridNotice) return;
    const rows = S.state && S.state.grid ? S.state.grid.rows : 7;
    const place = pos && pos[0] < rows / 2 ? "bottom" : "top";
    el.gridNotice.textContent = text || "";
    el.gridNotice.className = `grid-notice grid-notice-${tone || "info"} grid-notice-${place}`;
    el.gridNotice.hidden = !text;
  }

  function showMoving() {
    el.questionStep.hidden = true;
    el.questionText.textContent = t("The agent is moving…");
    const answers = el.answers;
    while (answers.firstChild) answers.removeChild(answers.firstChild);
    answers.dataset.kind = "";
  }

  async function animateMoves(moves, nextState) {
    clearLayer(overlayLayer());
    setEarlier(false);
    if (!moves.length) return;
    showMoving();
    const state = S.state || nextState;
    let pos = moves[0].from || (state && state.agent) || S.agentPos;
    let g = placeAgent(pos, "");
    let steps = state && state.episode_steps !== undefined ? Number(state.episode_steps) : null;
    for (const m of moves) {
      if (!m || !Array.isArray(m.to)) continue;
      if (Array.isArray(m.from) && !samePos(m.from, pos)) {
        pos = m.from;
        g = placeAgent(pos, "");
      }
      await tween(g, pos, m.to, STEP_MS);
      pos = m.to;
      S.agentPos = [pos[0], pos[1]];
      el.grid.setAttribute("aria-label", describeGrid(pos, false));
      if (steps !== null) {
        steps += 1;
        el.statusSteps.textContent = String(steps);
      }
      if (m.drowned) {
        g.classList.add("agent-drowned");
        drawSplash(pos);
        showMessage(t("The agent fell into the water!"), "danger");
        showGridNotice(t("The agent fell into the water!"), "danger", pos);
        await sleep(DROWN_PAUSE_MS);
        showGridNotice("");
      } else if (m.goal) {
        g.classList.add("agent-goal");
        showMessage(t("Reached the goal!"), "success");
        showGridNotice(t("Reached the goal!"), "success", pos);
        await sleep(GOAL_PAUSE_MS);
        showGridNotice("");
      } else {
        await sleep(STEP_PAUSE_MS);
      }
    }
  }

  function drawSplash(pos) {
    const overlay = overlayLayer();
    if (!overlay) return;
    const cx = pos[1] * CELL + CELL / 2;
    const cy = pos[0] * CELL + CELL / 2;
    const g = svg("g", { class: "splash" }, overlay);
    svg("circle", { cx, cy, r: CELL * 0.46, class: "splash-ring" }, g);
    svgText("!", { x: cx + CELL * 0.3, y: cy - CELL * 0.22, class: "splash-mark", "font-size": CELL * 0.4 }, g);
  }

  // ---- legend (instructions) ------------------------------------------------------------------

  function drawLegend() {
    for (const span of document.querySelectorAll(".legend-swatch[data-swatch]")) {
      const kind = span.dataset.swatch;
      const root = svg("svg", { viewBox: "0 0 100 100", class: "swatch", "aria-hidden": "true", focusable: "false" });
      if (kind === "wall") drawCell(root, WALL, 0, 0, 100);
      else if (kind === "water") drawCell(root, WATER, 0, 0, 100);
      else if (kind === "goal") drawCell(root, GOAL, 0, 0, 100);
      else if (kind === "road") drawCell(root, FREE, 0, 0, 100);
      else if (kind === "agent") {
        drawCell(root, FREE, 0, 0, 100);
        const g = drawAgent(root, 100, "");
        g.setAttribute("transform", "translate(50 50)");
      } else if (kind === "arrows") {
        drawCell(root, FREE, 0, 0, 100);
        const g = svg("g", { class: "arrow arrow-first" }, root);
        const pts = "88,50 64,35 64,65";
        svg("line", { x1: 12, y1: 50, x2: 66, y2: 50, class: "arrow-halo" }, g);
        svg("polygon", { points: pts, class: "arrow-head-halo" }, g);
        svg("line", { x1: 12, y1: 50, x2: 66, y2: 50, class: "arrow-shaft" }, g);
        svg("polygon", { points: pts, class: "arrow-head" }, g);
        svgText("1", { x: 30, y: 34, class: "arrow-label", "font-size": 30 }, root);
      }
      span.appendChild(root);
    }
  }

  // ---- start / completion ---------------------------------------------------------------------

  async function startTraining(fromBoot) {
    if ((S.view !== "instructions" && fromBoot !== true) || !S.state || S.starting) return;
    S.starting = true;
    if (Protocol) await Protocol.beforeTraining(S.state); // the practice round, if due
    S.starting = false;
    applyState(S.state, false);
  }

  function copyCode() {
    const code = el.completionCode.textContent || "";
    const done = (ok) => {
      el.copyFeedback.textContent = ok ? t("Copied.") : t("Select the code and copy it (Ctrl+C).");
    };
    const select = () => {
      const range = document.createRange();
      range.selectNodeContents(el.completionCode);
      const sel = window.getSelection();
      sel.removeAllRanges();
      sel.addRange(range);
    };
    select();
    if (navigator.clipboard && window.isSecureContext) {
      navigator.clipboard.writeText(code).then(
        () => done(true),
        () => done(false)
      );
    } else {
      let ok = false;
      try {
        ok = document.execCommand("copy");
      } catch (err) {
        ok = false;
      }
      done(ok);
    }
  }

  // ---- boot -----------------------------------------------------------------------------------

  async function init() {
    setSync(false);
    setQuerySync(null);
    if (/^[a-z-]+$/.test(algorithm)) body.classList.add("algorithm-" + algorithm);
    drawLegend();
    document.addEventListener("keydown", onKeyDown);
    el.answers.addEventListener("click", onAnswerClick);
    el.start.addEventListener("click", () => startTraining(false));
    if (el.copyCode) el.copyCode.addEventListener("click", copyCode);
    if ($("show-me")) $("show-me").addEventListener("click", showMe);
    el.completionCode.addEventListener("click", () => {
      const range = document.createRange();
      range.selectNodeContents(el.completionCode);
      const sel = window.getSelection();
      sel.removeAllRanges();
      sel.addRange(range);
    });
    if (!token) {
      showError(t("This participant link is not valid. Please check the link you were given."));
      return;
    }
    const state = await fetchState();
    if (!state) return;
    S.state = state;
    if (Protocol) Protocol.attach(showView);
    const step = Protocol ? await Protocol.start(state) : "instructions"; // the consent page, if due
    if (step === "declined") return;
    if (state.status === "created" && step === "instructions") {
      showView("instructions");
      el.start.focus({ preventScroll: true });
    } else if (state.status === "created") {
      startTraining(true);
    } else {
      applyState(state, false);
    }
  }

  init();
})();
