// Following a background job from its page: poll its JSON progress every second, hand each reply
// to the page's show(), and call ended() once the job has finished or failed; a 401 or a 404
// stops the polling with a message in the element's status. analysis.js (simulation runs) and
// planning.js (plans) use it.
"use strict";

window.jobProgress = (function () {
  const POLL_MS = 1000;
  const ENDED = ["finished", "failed"];

  function follow(element, { url, noun, show, ended }) {
    async function tick() {
      try {
        const response = await fetch(url, { headers: { Accept: "application/json" }, credentials: "same-origin" });
        if (response.status === 401 || response.status === 404) {
          element.querySelector("[data-role=status]").textContent =
            response.status === 401 ? `log in again to follow this ${noun}` : `${noun} not found`;
          return;
        }
        if (response.ok) {
          const progress = await response.json();
          show(element, progress);
          if (ENDED.includes(progress.status)) {
            ended(element, progress);
            return;
          }
        }
      } catch (_error) {
        // the server may be restarting: try again later
      }
      window.setTimeout(tick, POLL_MS);
    }
    window.setTimeout(tick, POLL_MS);
  }

  return { ENDED, follow };
})();
