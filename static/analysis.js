// Simulation pages: keep each unfinished run's <progress> bar up to date by polling
// GET /dashboard/api/simulations/{id}; reload the page when a run marked data-reload ends.
"use strict";

(function () {
  const POLL_MS = 1000;
  const ENDED = ["finished", "failed"];

  function show(element, progress) {
    const bar = element.querySelector("progress");
    bar.max = progress.trials;
    bar.value = progress.trials_done;
    bar.textContent = `${progress.trials_done} / ${progress.trials}`;
    element.querySelector("[data-role=count]").textContent = `${progress.trials_done} / ${progress.trials}`;
    const status = element.querySelector("[data-role=status]");
    status.textContent = progress.status;
    status.className = `run-status status-${progress.status}`;
    const error = element.querySelector("[data-role=error]");
    error.textContent = progress.error || "";
    error.hidden = !progress.error;
    element.dataset.status = progress.status;
  }

  function watch(element) {
    const url = `/dashboard/api/simulations/${encodeURIComponent(element.dataset.runProgress)}`;
    async function tick() {
      try {
        const response = await fetch(url, { headers: { Accept: "application/json" }, credentials: "same-origin" });
        if (response.status === 401 || response.status === 404) {
          element.querySelector("[data-role=status]").textContent =
            response.status === 401 ? "log in again to follow this run" : "run not found";
          return;
        }
        if (response.ok) {
          const progress = await response.json();
          show(element, progress);
          if (ENDED.includes(progress.status)) {
            if (element.dataset.reload === "true") window.location.reload();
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

  document.querySelectorAll("[data-run-progress]").forEach((element) => {
    if (!ENDED.includes(element.dataset.status)) watch(element);
  });
})();
