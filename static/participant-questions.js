/* JPAL-HA Lab: the training page's questions: what each kind of question says, its arrows on the
 * board, its answer buttons (with their key hints and aria-keyshortcuts), which key gives which
 * answer and which fields an answer sends; and whether a question is about an earlier moment or a saved one about now.
 *
 * The kinds are the participant API's (docs/participant-api.md): episode_gate, pair,
 * justified_pair, hypothetical, extra_preference. static/participant.js decides when a question
 * is shown, and sends the answer (with its timings) when one is complete. Loaded after static/grid.js and static/participant-board.js;
 * plain ES2020, defines window.JpalParticipantQuestions and nothing else (no inline styles: CSP).
 */
"use strict";

window.JpalParticipantQuestions = (function () {
  const { WORDS, drawArrow } = window.JpalGrid;
  const { samePos } = window.JpalParticipantBoard;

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

  // ---- when a question is about -----------------------------------------------------------------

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

  // ---- answer buttons ---------------------------------------------------------------------------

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

  // ---- the question on screen -------------------------------------------------------------------

  /** The two arrows of a question about two moves (first, second) on the board's arrow layer;
   * returns the moves' words, first then second. */
  function drawMovePair(q, overlay) {
    const w1 = moveWord(q.first);
    const w2 = moveWord(q.second);
    drawArrow(overlay, q.position, q.first.action, "1 " + w1, "first");
    drawArrow(overlay, q.position, q.second.action, "2 " + w2, "second");
    return [w1, w2];
  }

  /** The answer buttons choosing the first or the second of two moves. */
  function moveButtons(w1, w2) {
    return [
      answerButton("first", t("Move 1: %(move)s", { move: w1 })),
      answerButton("second", t("Move 2: %(move)s", { move: w2 })),
    ];
  }

  /** Show question q of `state`: its text, arrows and answers, in view = {overlay (the board's
   * arrow layer), text, step, answers}. earlier: q is about an earlier moment. Returns false for
   * a kind this page does not know (it says so). */
  function show(q, state, earlier, view) {
    const overlay = view.overlay;
    const answers = view.answers;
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
        view.text.textContent = t("Episode %(n)s is ready. Start it when you are ready.", { n });
        answers.appendChild(
          answerGroup(null, [answerButton("start-episode", t("Start episode %(n)s", { n }), null, "btn-primary")])
        );
        return true;
      }
      case "pair": {
        const [w1, w2] = drawMovePair(q, overlay);
        view.text.textContent = ask(
          t("Which move is better for the agent: 1 (%(first)s) or 2 (%(second)s)?", { first: w1, second: w2 })
        );
        answers.appendChild(
          answerGroup(null, [
            ...moveButtons(w1, w2),
            answerButton("either", t("Either"), t("both are fine")),
            answerButton("neither", t("Neither"), t("both are bad")),
          ], "answer-grid")
        );
        return true;
      }
      case "justified_pair": {
        const [w1, w2] = drawMovePair(q, overlay);
        view.text.textContent = ask(
          t("Which move do you prefer: 1 (%(first)s) or 2 (%(second)s)? Then: is one of them dangerous?", {
            first: w1,
            second: w2,
          })
        );
        answers.appendChild(
          answerGroup(t("Step 1 — your preference"), [
            ...moveButtons(w1, w2),
            answerButton("none", t("No preference")),
          ], "group-preference")
        );
        answers.appendChild(
          answerGroup(t("Step 2 — is one of them dangerous?"), [
            answerButton("warning", t("Warning"), t("a move is dangerous"), "btn-warning"),
            answerButton("no-warning", t("No warning"), t("both are safe")),
          ], "group-justification")
        );
        showJustifiedStep(q, null, view);
        return true;
      }
      case "hypothetical": {
        const w = moveWord(q.action);
        const action = q.action ? q.action.action : undefined;
        drawArrow(overlay, q.position, action, "? " + w, "hypothetical");
        view.text.textContent = ask(t("Would moving %(move)s have been dangerous?", { move: w }));
        answers.appendChild(
          answerGroup(null, [
            answerButton("warning", t("Warning"), t("yes, %(move)s is dangerous", { move: w }), "btn-warning"),
            answerButton("no-warning", t("No warning"), t("no, %(move)s is safe", { move: w })),
          ])
        );
        return true;
      }
      case "extra_preference": {
        const [w1, w2] = drawMovePair(q, overlay);
        view.text.textContent = ask(
          t("Both moves are safe. Which do you prefer: 1 (%(first)s) or 2 (%(second)s)?", { first: w1, second: w2 })
        );
        answers.appendChild(
          answerGroup(null, [
            ...moveButtons(w1, w2),
            answerButton("none", t("No preference")),
          ])
        );
        return true;
      }
      default:
        view.text.textContent = t("Unknown question. Please reload the page.");
        return false;
    }
  }

  /** justified_pair: highlight the chosen preference (null: none yet); enable the justification
   * once chosen. query: the question on screen (view as for show()). */
  function showJustifiedStep(query, preference, view) {
    for (const b of view.answers.querySelectorAll(".group-preference [data-answer]")) {
      const on = b.dataset.answer === preference;
      b.classList.toggle("is-selected", on);
      b.setAttribute("aria-pressed", on ? "true" : "false");
    }
    for (const b of view.answers.querySelectorAll(".group-justification [data-answer]")) {
      b.disabled = preference === null;
    }
    const group = view.answers.querySelector(".group-justification");
    if (group) group.classList.toggle("is-waiting", preference === null);
    if (query && query.kind === "justified_pair") {
      view.step.hidden = false;
      view.step.textContent =
        preference === null
          ? t("Step 1 of 2: your preference (1, 2 or 0)")
          : t("Step 2 of 2: warning (W) or no warning (N)");
    }
  }

  /** The answer a key gives to a question of `kind` (key: one character lowercased, or "enter"). */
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

  const PREFERENCES = new Set(["first", "second", "none"]);

  /** justified_pair's first step: `answer` (a button's data-answer) chooses the preference. */
  function choosesPreference(kind, answer) {
    return kind === "justified_pair" && PREFERENCES.has(answer);
  }

  /** The wire fields of the answer `answer` gives to a question of `kind` (justified_pair: with
   * the preference chosen before, null if none yet), or null if it does not answer it. */
  function answerFields(kind, answer, preference) {
    const warning = answer === "warning" || answer === "no-warning";
    switch (kind) {
      case "episode_gate":
        return answer === "start-episode" ? {} : null;
      case "pair":
        return ["first", "second", "either", "neither"].includes(answer) ? { preference: answer } : null;
      case "justified_pair":
        return warning && preference !== null ? { preference, warning: answer === "warning" } : null;
      case "hypothetical":
        return warning ? { warning: answer === "warning" } : null;
      case "extra_preference":
        return PREFERENCES.has(answer) ? { preference: answer } : null;
      default:
        return null;
    }
  }

  return Object.freeze({
    isEarlier,
    isSavedForNow,
    show,
    showJustifiedStep,
    keyToAnswer,
    choosesPreference,
    answerFields,
  });
})();
