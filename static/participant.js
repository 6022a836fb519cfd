/* JPAL-HA Lab: participant page: the flow of the training page (views, questions, keys,
 * answers, moves, completion).
 *
 * Talks to the participant JSON API (docs/participant-api.md) through static/participant-api.js
 * (loaded before it: the requests and their retries); this file decides what each answer shows.
 * Loaded before it, each with its own part of the page: static/participant-views.js (the views,
 * message line, status bar, completion code), static/participant-board.js (grid, agent, move
 * animation, legend) and static/participant-questions.js (what each kind of question says and
 * offers, its keys and the fields of its answer).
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
  // This page's parts (see above), each loaded before this file.
  const Views = window.JpalParticipantViews;
  const Board = window.JpalParticipantBoard;
  const Questions = window.JpalParticipantQuestions;

  // ---- element lookup -------------------------------------------------------------------------

  const $ = (id) => document.getElementById(id);
  const el = {
    start: $("start-button"),
    grid: $("grid"),
    earlier: $("earlier-banner"),
    saved: $("saved-banner"),
    gridNotice: $("grid-notice"),
    questionStep: $("question-step"),
    questionText: $("question-text"),
    answers: $("answers"),
    errorText: $("error-text"),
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
  };

  // ---- small helpers --------------------------------------------------------------------------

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

  const { showMessage, clearMessage, showConnectionProblem, renderStatus } = Views;

  function showView(name) {
    S.view = name;
    Views.show(name);
    if (Protocol) Protocol.viewShown(name); // page timings (static/protocol.js)
  }

  function showError(text) {
    setSync(false);
    S.query = null;
    setQuerySync(null);
    if (text) el.errorText.textContent = text;
    showView("error");
  }

  // The walk to the completion view runs once: a second finished state (a refresh that was due,
  // a resent answer's reply) only refills the view, instead of wiring the questionnaire's form
  // a second time or starting a second debrief walk.
  let completion = null;

  function showCompletion(state) {
    setSync(false);
    S.query = null;
    setQuerySync(null);
    if (state.robot_pending && !S.robotLetGo) {
      showRobotFinishing(state); // the robot still drives the last moves and the greedy walk
      return;
    }
    stopRobotFinishing();
    Views.fillCompletion(state);
    if (!completion) completion = walkToCompletion(state);
    return completion;
  }

  async function walkToCompletion(state) {
    if (Protocol) await Protocol.beforeCompletion(); // the questionnaire first, if due
    showView("completion");
    if (Protocol) Protocol.afterCompletion(state); // the debrief's greedy walk
  }

  /** A timed-out (or declined) session: say so, and offer the study's screen-out redirect. */
  function showScreenout(state) {
    showError(Views.screenoutText(state));
    Views.fillScreenout(state);
  }

  // ---- the board and the question on it -------------------------------------------------------

  const board = Board.create({ grid: el.grid, earlier: el.earlier, gridNotice: el.gridNotice });
  // Where a question is written (static/participant-questions.js).
  const questionView = () => ({
    overlay: board.overlay(),
    text: el.questionText,
    step: el.questionStep,
    answers: el.answers,
  });

  /** Render the state's pending query (grid, text, buttons). keepTiming: same question again. */
  function renderQuestion(state, keepTiming) {
    const q = state.query;
    S.query = q;
    S.preference = null;
    S.preferenceAt = 0;
    setSync(false);
    setQuerySync(q);
    renderStatus(state);
    board.build(state.grid);
    board.clearOverlay();

    const earlier = Questions.isEarlier(q, state);
    const agentPos = q && q.position ? q.position : state.agent;
    board.setEarlier(earlier);
    el.saved.hidden = !Questions.isSavedForNow(q, state);
    board.placeAgent(agentPos, earlier ? "agent-earlier" : "");
    board.label(agentPos, earlier);
    if (q && q.board_hidden) board.hideAgentForRobot();

    const answers = el.answers;
    while (answers.firstChild) answers.removeChild(answers.firstChild);
    el.questionStep.hidden = true;
    el.questionStep.textContent = "";
    answers.dataset.kind = q ? q.kind : "";

    if (!q) {
      el.questionText.textContent = t("Please wait…");
      return;
    }
    if (!Questions.show(q, state, earlier, questionView())) return;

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
    Questions.showJustifiedStep(S.query, S.preference, questionView());
  }

  // ---- input ----------------------------------------------------------------------------------

  function elapsed(now) {
    return Math.max(1, Math.round(now - S.shownAt));
  }

  /** One answer input (key or click). Returns true if it was used. */
  function handleInput(answer) {
    const q = S.query;
    if (!q || !S.accepting || S.busy || S.acceptedSeqs.has(q.seq)) return false;
    const now = performance.now();
    if (Questions.choosesPreference(q.kind, answer)) {
      S.preference = answer;
      S.preferenceAt = now;
      updateJustifiedPair();
      return true;
    }
    const fields = Questions.answerFields(q.kind, answer, S.preference);
    if (!fields) return false;
    if (q.kind === "justified_pair") fields.preference_ms = Math.min(elapsed(S.preferenceAt), elapsed(now));
    submit(q, fields, now);
    return true;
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
    const answer = Questions.keyToAnswer(q.kind, key);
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

  // ---- a timeout while the page is open ---------------------------------------------------------

  // The state says how long until the session times out without an answer (idle_timeout_in):
  // the page looks again just after that, so an open page says so within a second or two (the
  // answer of another tab may have moved the limit: then it waits for the new one).
  const IDLE_RECHECK_MAX_S = 300;
  let idleTimer = null;

  function watchIdle(state) {
    if (idleTimer) clearTimeout(idleTimer);
    idleTimer = null;
    const left = state ? state.idle_timeout_in : null;
    if (typeof left !== "number") return;
    idleTimer = setTimeout(checkIdle, Math.min(left + 1, IDLE_RECHECK_MAX_S) * 1000);
  }

  async function checkIdle() {
    idleTimer = null;
    const res = await api.getState();
    if (res.status !== 200 || !res.data) return;
    if (res.data.status === "timed_out") {
      S.state = res.data;
      showScreenout(res.data);
    } else {
      watchIdle(res.data);
    }
  }

  /** Show what a state calls for. */
  function applyState(state, keepTiming) {
    S.state = state;
    watchIdle(state);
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

  /** A finished session whose robot still drives the last moves and the greedy walk: the
   * completion page (questionnaire, code, debrief) waits, saying so, until the robot is done. A
   * late or offline robot does not strand the participant: the page says so and offers to go on
   * (and goes on by itself if the robot catches up first). data-robot-finishing on <body>:
   * moving | late | offline while it waits (for automated tests). */
  let finishingTimer = null;

  function showRobotFinishing(state) {
    if (S.view !== "training" || body.dataset.robotFinishing === undefined) {
      showView("training");
      renderQuestion(Object.assign({}, state, { query: null }), false);
    }
    const status = state.robot_status || "moving";
    if (body.dataset.robotFinishing !== status) {
      body.dataset.robotFinishing = status;
      el.questionText.textContent = state.robot_message
        ? t(state.robot_message)
        : t("The robot is driving the last moves and the way the agent learned. Please wait…");
      el.questionText.dataset.robot = status;
      const answers = el.answers;
      while (answers.firstChild) answers.removeChild(answers.firstChild);
      if (status !== "moving") answers.appendChild(robotContinueButton());
    }
    finishingTimer = setTimeout(pollRobotFinishing, ROBOT_POLL_MS);
  }

  function robotContinueButton() {
    const button = document.createElement("button");
    button.type = "button";
    button.id = "robot-continue";
    button.className = "btn btn-primary";
    button.textContent = t("Continue");
    button.addEventListener("click", () => {
      S.robotLetGo = true;
      showCompletion(S.state);
    });
    requestAnimationFrame(() => button.focus({ preventScroll: true }));
    return button;
  }

  async function pollRobotFinishing() {
    finishingTimer = null;
    const state = await fetchState();
    if (!state || S.robotLetGo || body.dataset.robotFinishing === undefined) return;
    S.state = state;
    if (state.status === "finished") showCompletion(state);
    else applyState(state, false);
  }

  function stopRobotFinishing() {
    if (finishingTimer) clearTimeout(finishingTimer);
    finishingTimer = null;
    delete body.dataset.robotFinishing;
    delete el.questionText.dataset.robot;
  }

  /** "Show me!" on the completion page: the learned greedy walk, animated (and driven by the robot). */
  async function showMe() {
    const res = await api.showMe();
    if (res.status !== 200 || !res.data || !Array.isArray(res.data.moves)) return;
    showView("training");
    board.build(S.state.grid);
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
      if (res.status === 200 && data.accepted === true && answeredElsewhere(query, data.state)) {
        // This question (and more) was answered in another tab: not this tab's moves, the current question.
        S.acceptedSeqs.add(query.seq);
        S.busy = false;
        applyState(data.state, false);
        showAnsweredElsewhere(data.state);
      } else if (res.status === 200 && data.accepted === true) {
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
        // Stale: answered elsewhere (another tab) or closed. Say so, and show the current state.
        S.busy = false;
        const state = await fetchState();
        if (state) {
          applyState(state, false);
          showAnsweredElsewhere(state);
        }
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

  /** Whether an accepted reply's state is past the question after `query` (another tab answered). */
  function answeredElsewhere(query, state) {
    return Boolean(state && state.query && state.query.seq > query.seq + 1);
  }

  /** The message of a stale tab, over the current question (or the closing view). */
  function showAnsweredElsewhere(state) {
    if (state.status !== "created" && state.status !== "running") return;
    body.dataset.stale = "1"; // for automated tests
    showMessage(t("This question was already answered in another window. Here is the current one."), "warning");
  }

  // ---- move animation -------------------------------------------------------------------------

  function showMoving() {
    el.questionStep.hidden = true;
    el.questionText.textContent = t("The agent is moving…");
    const answers = el.answers;
    while (answers.firstChild) answers.removeChild(answers.firstChild);
    answers.dataset.kind = "";
  }

  /** The agent's moves on the board (static/participant-board.js), from the state on screen. */
  function animateMoves(moves, nextState) {
    return board.animate(moves, S.state, nextState, {
      showMoving,
      showSteps: Views.showSteps,
      showMessage,
    });
  }

  // ---- start / completion ---------------------------------------------------------------------

  async function startTraining(fromBoot) {
    if ((S.view !== "instructions" && fromBoot !== true) || !S.state || S.starting) return;
    S.starting = true;
    if (Protocol) await Protocol.beforeTraining(S.state); // the practice round, if due
    S.starting = false;
    applyState(S.state, false);
  }

  // ---- boot -----------------------------------------------------------------------------------

  async function init() {
    setSync(false);
    setQuerySync(null);
    if (/^[a-z-]+$/.test(algorithm)) body.classList.add("algorithm-" + algorithm);
    Board.drawLegend();
    document.addEventListener("keydown", onKeyDown);
    el.answers.addEventListener("click", onAnswerClick);
    el.start.addEventListener("click", () => startTraining(false));
    Views.attachCompletion();
    if ($("show-me")) $("show-me").addEventListener("click", showMe);
    if (!token) {
      showError(t("This participant link is not valid. Please check the link you were given."));
      return;
    }
    const state = await fetchState();
    if (!state) return;
    S.state = state;
    watchIdle(state); // also on the consent and instructions pages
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