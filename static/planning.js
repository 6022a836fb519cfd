// A plan's page: while the plan runs, poll GET /dashboard/api/plans/{id} (job-progress.js) and
// show its stage and progress; reload the page when it has ended (the server then shows the table
// and the plot).
"use strict";

(function () {
  const { ENDED, follow } = window.jobProgress;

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

  document.querySelectorAll("[data-plan-progress]").forEach((element) => {
    if (ENDED.includes(element.dataset.status)) return;
    follow(element, {
      url: `/dashboard/api/plans/${encodeURIComponent(element.dataset.planProgress)}`,
      noun: "plan",
      show,
      ended: () => window.location.reload(),
    });
  });
})();
