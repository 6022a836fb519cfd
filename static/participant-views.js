/* JPAL-HA Lab: what the training page shows around the question: which view is on screen, the
 * message line, the connection notice, the status bar, and the closing views (the completion
 * code with its copy button and the study's redirect links).
 *
 * static/participant.js decides when to show what; this file only writes it. It finds its own
 * elements (templates/participant.html); every text goes through t(). Plain ES2020, defines
 * window.JpalParticipantViews and nothing else (no inline styles: CSP).
 */
"use strict";

window.JpalParticipantViews = (function () {
  const $ = (id) => document.getElementById(id);
  const body = document.body;
  const el = {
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

  /** Show the view `name` (section#view-NAME) and no other; <body data-view> says which. */
  function show(name) {
    body.dataset.view = name;
    for (const node of document.querySelectorAll("section.view")) node.hidden = node.id !== "view-" + name;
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

  // ---- status bar -----------------------------------------------------------------------------

  function renderStatus(state) {
    el.statusEpisode.textContent = String(state.episode ?? "–");
    el.statusSteps.textContent = String(state.episode_steps ?? "–");
    el.statusQuestions.textContent = String(state.questions_answered ?? "–");
    el.statusDeaths.textContent = String(state.deaths ?? "–");
  }

  /** The step count while the agent moves (one more per move). */
  function showSteps(steps) {
    el.statusSteps.textContent = String(steps);
  }

  // ---- the closing views ----------------------------------------------------------------------

  /** The completion view's code, and the study's completion redirect when it has one. */
  function fillCompletion(state) {
    el.completionCode.textContent = state && state.completion_code ? String(state.completion_code) : "—";
    // The study's completion redirect (code appended as cc=), when it has one: the primary action,
    // above the code (on Prolific, closing the page instead skips the automatic completion).
    const link = $("completion-link");
    if (state && state.completion_url && link) {
      link.href = String(state.completion_url);
      $("completion-continue").hidden = false;
      const hint = $("completion-code-hint");
      if (hint && hint.dataset.withRedirect) hint.textContent = hint.dataset.withRedirect;
    }
  }

  /** The text of the error view: why a timed-out (or declined) session ends. */
  function screenoutText(state) {
    return state.status === "timed_out"
      ? t("This session has timed out because no answer came for a long time. Your answers so far are kept.")
      : t("You chose not to take part. Thank you for your time.");
  }

  /** The error view's title for a timed-out (or declined) session, and the screen-out redirect. */
  function fillScreenout(state) {
    el.errorTitle.textContent = state.status === "timed_out" ? t("This session has timed out") : t("Thank you");
    // Its own id: the declined view's #screenout-link is another element, always in the page.
    if (state.screenout_url && !$("error-screenout-link")) {
      const link = document.createElement("a");
      link.id = "error-screenout-link";
      link.className = "btn";
      link.href = String(state.screenout_url);
      link.textContent = t("Return to the study platform");
      el.errorText.after(link);
    }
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

  /** The completion code's copy button; a click on the code selects it. */
  function attachCompletion() {
    if (el.copyCode) el.copyCode.addEventListener("click", copyCode);
    el.completionCode.addEventListener("click", () => {
      const range = document.createRange();
      range.selectNodeContents(el.completionCode);
      const sel = window.getSelection();
      sel.removeAllRanges();
      sel.addRange(range);
    });
  }

  return Object.freeze({
    show,
    showMessage,
    clearMessage,
    showConnectionProblem,
    renderStatus,
    showSteps,
    fillCompletion,
    screenoutText,
    fillScreenout,
    attachCompletion,
  });
})();
