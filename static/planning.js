// A plan's page: while the plan runs, poll GET /dashboard/api/plans/{id} and show its stage and
// progress; reload the page when it has ended (the server then shows the table and the plot).
"use strict";

(function () {
  const POLL_MS = 1000;
  const ENDED = ["finished", "failed"];

  function show(element, progress) {
    const bar = element.querySelector("progress");
    bar.max = Math.max(progress.total, 1);
    bar.value = progress.done;
    bar.textContent = `${progress.done} / ${progress.total}`;
    element.querySelector("[data-role=count]").textContent = `${progress.done} / ${progress.total}`;
    element.querySelector("[data-role=stage]").textContent = progress.stage
      ? `stage ${progress.stage_number} of ${progress.stages}: ${progress.stage}`
      : "";
    const status = element.querySelector("[data-role=status]");
    status.textContent = progress.status;
    status.className = `run-status status-${progress.status}`;
    element.dataset.status = progress.status;
  }

  function watch(element) {
    const url = `/dashboard/api/plans/${encodeURIComponent(element.dataset.planProgress)}`;
    async function tick() {
      try {
        const response = await fetch(url, { headers: { Accept: "application/json" }, credentials: "same-origin" });
        if (response.status === 401 || response.status === 404) {
          element.querySelector("[data-role=status]").textContent =
            response.status === 401 ? "log in again to follow this plan" : "plan not found";
          return;
        }
        if (response.ok) {
          const progress = await response.json();
          show(element, progress);
          if (ENDED.includes(progress.status)) {
            window.location.reload();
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

  document.querySelectorAll("[data-plan-progress]").forEach((element) => {
    if (!ENDED.includes(element.dataset.status)) watch(element);
  });
})();
