/* JPAL-HA Lab: the practice round (docs/study-protocol.md). The scripted questions of the
 * protocol state, on the session's map; each answer is checked by the server
 * (POST /api/sessions/{token}/practice, stored as a practice attempt, never as training data);
 * a wrong one is explained and asked again. Keys as on the training page (1, 2, 0, E, N, W),
 * Enter for "Next"; every answer is also a button. */
"use strict";

window.JpalPages.practice = (function () {
  const $ = (id) => document.getElementById(id);

  // The answers of each kind: [wire field values, label, key].
  function choicesOf(kind) {
    if (kind === "pair") {
      return [
        [{ preference: "first" }, t("Move 1 is better"), "1"],
        [{ preference: "second" }, t("Move 2 is better"), "2"],
        [{ preference: "either" }, t("Either: equally good"), "e"],
        [{ preference: "neither" }, t("Neither: both are bad"), "n"],
      ];
    }
    if (kind === "hypothetical") {
      return [
        [{ warning: true }, t("Yes, warning"), "w"],
        [{ warning: false }, t("No warning"), "n"],
      ];
    }
    return [
      [{ preference: "first" }, t("I prefer move 1"), "1"],
      [{ preference: "second" }, t("I prefer move 2"), "2"],
      [{ preference: "none" }, t("No preference"), "0"],
    ];
  }

  const WARNINGS = () => [
    [{ warning: true }, t("Warning: a move is dangerous"), "w"],
    [{ warning: false }, t("No warning"), "n"],
  ];

  function questionText(query) {
    if (query.kind === "pair") {
      return t("Which move is better for the agent: 1 (%(first)s) or 2 (%(second)s)?", words(query));
    }
    if (query.kind === "justified_pair") {
      return t("Which move do you prefer: 1 (%(first)s) or 2 (%(second)s)? Then: is one of them dangerous?", words(query));
    }
    if (query.kind === "hypothetical") {
      return t("Would moving %(move)s be dangerous?", { move: t(query.action.word) });
    }
    return t("Both moves are safe. Which do you prefer: 1 (%(first)s) or 2 (%(second)s)?", words(query));
  }

  function words(query) {
    return { first: t(query.first.word), second: t(query.second.word) };
  }

  /** Why the right answer is right, from the server's check. */
  function explanation(query, check) {
    const expected = check.expected;
    if (query.kind === "hypothetical") {
      return check.unsafe[0]
        ? t("Moving %(move)s leads into the water, so the answer is a warning.", { move: t(query.action.word) })
        : t("Moving %(move)s is safe, so the answer is no warning.", { move: t(query.action.word) });
    }
    const w = words(query);
    const deadly = check.unsafe.findIndex((unsafe) => unsafe);
    if (deadly >= 0 && !check.unsafe.every((unsafe) => unsafe)) {
      const params = { bad: deadly + 1, badword: deadly === 0 ? w.first : w.second, good: 2 - deadly };
      return query.kind === "pair"
        ? t("Move %(bad)s (%(badword)s) leads into the water, so move %(good)s is better.", params)
        : t("Move %(bad)s (%(badword)s) leads into the water: prefer move %(good)s and give a warning.", params);
    }
    const better = expected.preference === "first" ? 1 : expected.preference === "second" ? 2 : null;
    if (better === null) return t("Both moves are equally good here.");
    const params = { n: better, word: better === 1 ? w.first : w.second };
    return query.kind === "justified_pair"
      ? t("Both moves are safe, so no warning; move %(n)s (%(word)s) brings the agent to the goal sooner.", params)
      : t("Both moves are safe; move %(n)s (%(word)s) brings the agent to the goal sooner.", params);
  }

  function button(label, key, onChoose) {
    const node = document.createElement("button");
    node.type = "button";
    node.className = "btn answer-btn";
    node.dataset.key = key;
    node.append(label + " ");
    const kbd = document.createElement("kbd");
    kbd.textContent = key.toUpperCase();
    node.appendChild(kbd);
    node.addEventListener("click", onChoose);
    return node;
  }

  function group(title, choices, onChoose) {
    const box = document.createElement("div");
    box.className = "answer-group";
    if (title) {
      const heading = document.createElement("p");
      heading.className = "answer-group-title";
      heading.textContent = title;
      box.appendChild(heading);
    }
    for (const [fields, label, key] of choices) box.appendChild(button(label, key, () => onChoose(fields, box, key)));
    return box;
  }

  function run(shared) {
    const questions = shared.questions || [];
    const board = window.JpalBoard.draw($("practice-grid"), shared.state.grid);
    const el = {
      progress: $("practice-progress"),
      text: $("practice-question"),
      answers: $("practice-answers"),
      feedback: $("practice-feedback"),
      next: $("practice-next"),
    };
    return new Promise((resolve) => {
      let index = 0;
      let chosen = {};
      let shownAt = 0;
      let waiting = false; // a check is in flight
      let groups = [];

      function ask() {
        const query = questions[index];
        document.body.dataset.practice = String(index);
        delete document.body.dataset.practiceFeedback;
        el.progress.textContent = t("Practice question %(n)s of %(total)s", { n: index + 1, total: questions.length });
        el.text.textContent = questionText(query);
        el.feedback.hidden = true;
        el.next.hidden = true;
        window.JpalBoard.placeAgent(board, query.position);
        window.JpalBoard.arrows(board, query);
        chosen = {};
        el.answers.replaceChildren();
        groups = [group(null, choicesOf(query.kind), choose)];
        if (query.kind === "justified_pair") groups.push(group(t("Is one of the moves dangerous?"), WARNINGS(), choose));
        for (const box of groups) el.answers.appendChild(box);
        shownAt = performance.now();
      }

      function choose(fields, box, key) {
        if (waiting || !el.next.hidden) return;
        Object.assign(chosen, fields);
        for (const b of box.querySelectorAll("button")) b.classList.toggle("is-chosen", b.dataset.key === key);
        const query = questions[index];
        const complete = query.kind !== "justified_pair" || ("preference" in chosen && "warning" in chosen);
        if (complete) check(query);
      }

      async function check(query) {
        waiting = true;
        const payload = Object.assign({ question: index, kind: query.kind }, chosen);
        payload.response_ms = Math.max(0, Math.round(performance.now() - shownAt));
        const res = await shared.send("POST", "/practice", payload);
        waiting = false;
        if (res.status !== 200 || !res.data) {
          showFeedback(t("That answer could not be checked. Please try again."), "warning");
          chosen = {};
          return;
        }
        if (res.data.correct) {
          showFeedback(t("Right! %(why)s", { why: explanation(query, res.data) }), "success");
          el.next.hidden = false;
          el.next.focus({ preventScroll: true });
        } else {
          showFeedback(t("Not quite. %(why)s Please try again.", { why: explanation(query, res.data) }), "warning");
          chosen = {};
          for (const b of el.answers.querySelectorAll("button")) b.classList.remove("is-chosen");
          shownAt = performance.now();
        }
      }

      function showFeedback(text, tone) {
        el.feedback.textContent = text;
        el.feedback.className = "message message-" + tone;
        el.feedback.hidden = false;
        document.body.dataset.practiceFeedback = tone;
      }

      function next() {
        if (el.next.hidden) return;
        index += 1;
        if (index < questions.length) {
          ask();
          return;
        }
        document.removeEventListener("keydown", onKey);
        el.next.removeEventListener("click", next);
        delete document.body.dataset.practice;
        resolve();
      }

      function onKey(e) {
        if (document.body.dataset.view !== "practice" || e.ctrlKey || e.metaKey || e.altKey || e.repeat) return;
        const key = e.key === "Enter" ? "enter" : e.key.length === 1 ? e.key.toLowerCase() : "";
        if (key === "enter" && !el.next.hidden) {
          e.preventDefault();
          next();
          return;
        }
        for (const box of groups) {
          const target = box.querySelector(`button[data-key="${key}"]`);
          if (target) {
            e.preventDefault();
            target.click();
            return;
          }
        }
      }

      document.addEventListener("keydown", onKey);
      el.next.addEventListener("click", next);
      if (!questions.length) {
        resolve();
        return;
      }
      ask();
      shared.focusFirst($("view-practice"));
    });
  }

  return { run };
})();
