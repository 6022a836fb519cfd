/* JPAL-HA Lab: the study protocol around the training (docs/study-protocol.md).
 *
 * Consent -> instructions -> practice -> training -> questionnaire -> debrief, each page optional
 * per study. This file holds what the pages share: the protocol state from the server
 * (GET /api/sessions/{token}/protocol), JSON requests, the page timings (POST .../pages when a
 * page is entered and left) and the hooks participant.js calls where it switches views. Each page's
 * own code is in its own file (consent.js, practice.js, questionnaire.js, debrief.js), which
 * registers itself in window.JpalPages. Plain ES2020, no inline scripts or styles (CSP).
 */
"use strict";

window.JpalPages = window.JpalPages || {};

window.JpalProtocol = (function () {
  const body = document.body;
  const token = body.dataset.token || "";
  const API = "/api/sessions/" + encodeURIComponent(token);
  const PAGE_OF_VIEW = {
    consent: "consent",
    instructions: "instructions",
    practice: "practice",
    training: "training",
    questionnaire: "questionnaire",
    completion: "debrief",
  };
  let protocol = null; // the last protocol state
  let showView = null; // participant.js's view switch
  let currentPage = null;

  async function send(method, path, payload) {
    for (let attempt = 0; attempt < 4; attempt++) {
      try {
        const res = await fetch(API + path, {
          method,
          headers: payload === undefined ? {} : { "Content-Type": "application/json" },
          body: payload === undefined ? undefined : JSON.stringify(payload),
          credentials: "same-origin",
          cache: "no-store",
          keepalive: method === "POST",
        });
        let data = null;
        try {
          data = await res.json();
        } catch (_error) {
          data = null;
        }
        if (res.status < 500 && res.status !== 429) return { status: res.status, data };
      } catch (_error) {
        // a network problem: try again shortly
      }
      await new Promise((resolve) => setTimeout(resolve, 400 * (attempt + 1)));
    }
    return { status: 0, data: null };
  }

  async function load() {
    const res = await send("GET", "/protocol");
    if (res.status === 200 && res.data) protocol = res.data;
    return protocol;
  }

  function visit(page, event) {
    return send("POST", "/pages", { page, event });
  }

  const ORDER = ["consent", "instructions", "practice", "training", "questionnaire", "debrief"];

  /** participant.js calls this on every view switch: the page left and the page entered. Pages
   * only go forward ("Show me!" on the completion page briefly shows the training view). */
  function viewShown(name) {
    const page = PAGE_OF_VIEW[name] || null;
    if (page === currentPage || (page && ORDER.indexOf(page) < ORDER.indexOf(currentPage))) return;
    if (currentPage) visit(currentPage, "left");
    currentPage = page;
    if (page) visit(page, "entered");
  }

  function show(name) {
    if (showView) showView(name);
  }

  function pageOn(name) {
    return Boolean(protocol && protocol.pages && protocol.pages[name]);
  }

  function focusFirst(root) {
    const target = root && root.querySelector("h2, button, input, textarea");
    if (target) {
      if (target.tagName === "H2") target.setAttribute("tabindex", "-1");
      target.focus({ preventScroll: false });
    }
  }

  /** At boot: run the consent page if it is due. Resolves to the step to go on with. */
  async function start(state) {
    await load();
    if (!protocol) return "training";
    if (protocol.step === "consent" && window.JpalPages.consent) {
      show("consent");
      protocol = await window.JpalPages.consent.run({ send, focusFirst });
    }
    if (protocol.step === "declined") {
      await showDeclined(state);
      return "declined";
    }
    return protocol.step;
  }

  async function showDeclined(state) {
    let url = state && state.screenout_url;
    if (!url) {
      // declined just now: the state read at boot had no screen-out redirect yet
      const res = await send("GET", "");
      url = res.status === 200 && res.data ? res.data.screenout_url : null;
    }
    if (url) {
      window.location.assign(String(url));
      return;
    }
    show("declined");
    focusFirst(document.getElementById("view-declined"));
  }

  /** Whether the instructions page is to be shown now. */
  function instructionsDue() {
    return !protocol || protocol.step === "instructions";
  }

  /** After the instructions (or instead of them): the practice round if it is due. */
  async function beforeTraining(state) {
    const due = protocol && protocol.pages.practice && ["instructions", "practice"].includes(protocol.step);
    if (!due || !window.JpalPages.practice) return;
    show("practice");
    await window.JpalPages.practice.run({ send, focusFirst, questions: protocol.practice, state });
    await visit("practice", "left");
    protocol.step = "training";
  }

  /** Before the completion view: the questionnaire if it is due. */
  async function beforeCompletion() {
    if (!protocol) await load();
    if (!protocol || protocol.step !== "questionnaire" || !window.JpalPages.questionnaire) {
      // just finished: ask again (the step read before the training may be instructions or
      // practice still: without a practice page nothing moved it on, and the questionnaire was skipped)
      if (protocol && ["instructions", "practice", "training"].includes(protocol.step)) await load();
      if (!protocol || protocol.step !== "questionnaire" || !window.JpalPages.questionnaire) return;
    }
    show("questionnaire");
    protocol = await window.JpalPages.questionnaire.run({ send, focusFirst });
  }

  /** Once the completion view shows: the debrief's greedy walk. */
  function afterCompletion(state) {
    if (pageOn("debrief") && window.JpalPages.debrief) window.JpalPages.debrief.run({ send, state });
  }

  function attach(viewSwitch) {
    showView = viewSwitch;
  }

  return Object.freeze({
    attach,
    start,
    viewShown,
    instructionsDue,
    beforeTraining,
    beforeCompletion,
    afterCompletion,
    declined: showDeclined,
    send,
  });
})();
