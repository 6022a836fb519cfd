// Simulation pages: keep each unfinished run's <progress> bar up to date by polling
// GET /dashboard/api/simulations/{id} (job-progress.js); reload the page when a run marked
// data-reload ends.
"use strict";

(function () {
  const { ENDED, follow } = window.jobProgress;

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

  document.querySelectorAll("[data-run-progress]").forEach((element) => {
    if (ENDED.includes(element.dataset.status)) return;
    follow(element, {
      url: `/dashboard/api/simulations/${encodeURIComponent(element.dataset.runProgress)}`,
      noun: "run",
      show,
      ended: () => {
        if (element.dataset.reload === "true") window.location.reload();
      },
    });
  });
})();
