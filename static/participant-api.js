/* JPAL-HA Lab: the participant page's client of the participant JSON API (docs/participant-api.md).
 *
 *   GET  /api/sessions/{token}          -> state
 *   POST /api/sessions/{token}/answers  -> {accepted, message, moves, state}
 *   POST /api/sessions/{token}/show-me  -> {moves}
 *
 * Loaded before static/participant.js, which draws the page; this file only talks to the server.
 * Network errors, 5xx and 429 are retried with exponential backoff until an answer comes, so a
 * caller gets {status, data} of a response the server meant (2xx with a body, or 4xx). While it
 * retries, onConnectionProblem(true) lets the page say so; onConnectionProblem(false) once through.
 * It shows no text of its own: what a status means for the participant is the page's to say.
 *
 * Plain ES2020, no dependencies; defines window.JpalParticipantApi and nothing else.
 */
"use strict";

window.JpalParticipantApi = (function () {
  const FIRST_RETRY_MS = 800;
  const LONGEST_RETRY_MS = 15000;
  const RETRY_JITTER_MS = 250;

  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

  /** One fetch; null on a network error. */
  async function send(method, url, payload) {
    const init = { method, headers: { Accept: "application/json" }, cache: "no-store", credentials: "same-origin" };
    if (payload !== undefined) {
      init.headers["Content-Type"] = "application/json";
      init.body = payload;
    }
    try {
      return await fetch(url, init);
    } catch (err) {
      return null;
    }
  }

  async function readJson(res) {
    try {
      return await res.json();
    } catch (err) {
      return null;
    }
  }

  /** fetch with retries on network errors and 5xx (and 429), with exponential backoff. */
  async function request(method, url, payload, onConnectionProblem) {
    let delay = FIRST_RETRY_MS;
    for (;;) {
      const res = await send(method, url, payload);
      if (res && res.status < 500 && res.status !== 429) {
        const data = await readJson(res);
        // A 2xx without a readable body is a transient problem: retried like a 5xx.
        if (!(res.ok && data === null)) {
          onConnectionProblem(false);
          return { status: res.status, data };
        }
      }
      onConnectionProblem(true);
      await sleep(delay + Math.floor(Math.random() * RETRY_JITTER_MS));
      delay = Math.min(delay * 2, LONGEST_RETRY_MS);
    }
  }

  /** The API of one session (its participant token); onConnectionProblem(bool) as above. */
  function connect(token, onConnectionProblem) {
    const base = "/api/sessions/" + encodeURIComponent(token);
    return {
      getState: () => request("GET", base, undefined, onConnectionProblem),
      // payload: the answer's JSON text, the same body for every retry (a repeat of an accepted answer gets 200 again)
      postAnswer: (payload) => request("POST", base + "/answers", payload, onConnectionProblem),
      showMe: () => request("POST", base + "/show-me", "{}", onConnectionProblem),
    };
  }

  return { connect };
})();
