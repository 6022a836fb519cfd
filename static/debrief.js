/* JPAL-HA Lab: the debrief on the completion page (docs/study-protocol.md): "see what you
 * taught", the trained agent's greedy walk (POST /api/sessions/{token}/show-me) animated on the
 * island, once when the page opens and again on the button. */
"use strict";

window.JpalPages.debrief = (function () {
  const STEP_MS = 350;
  const reducedMotion =
    typeof window.matchMedia === "function" && window.matchMedia("(prefers-reduced-motion: reduce)").matches;
  let walking = false;

  async function walk(shared, board, status) {
    if (walking) return;
    walking = true;
    document.body.dataset.debrief = "moving";
    status.textContent = t("The agent walks the way it learned…");
    const res = await shared.send("POST", "/show-me", {});
    const moves = res.status === 200 && res.data && Array.isArray(res.data.moves) ? res.data.moves : [];
    let pos = shared.state.grid.start;
    window.JpalBoard.placeAgent(board, pos);
    const { GOAL, WATER } = window.JpalGrid;
    const cells = shared.state.grid.cells;
    let ending = "";
    for (const move of moves) {
      if (!reducedMotion) await new Promise((resolve) => setTimeout(resolve, STEP_MS));
      pos = move.to;
      const kind = cells[pos[0]] ? cells[pos[0]][pos[1]] : null;
      ending = kind === GOAL ? "goal" : kind === WATER ? "water" : "";
      window.JpalBoard.placeAgent(board, pos, ending === "goal" ? "agent-goal" : ending === "water" ? "agent-drowned" : "");
    }
    document.body.dataset.debriefEnd = ending || "stopped";
    status.textContent =
      ending === "goal"
        ? t("The agent reached the goal in %(n)s steps.", { n: moves.length })
        : ending === "water"
          ? t("The agent fell into the water after %(n)s steps.", { n: moves.length })
          : t("The agent stopped after %(n)s steps without reaching the goal.", { n: moves.length });
    document.body.dataset.debrief = "done";
    walking = false;
  }

  function run(shared) {
    const root = document.getElementById("debrief-grid");
    if (!root || !shared.state || !shared.state.grid) return;
    const board = window.JpalBoard.draw(root, shared.state.grid);
    const status = document.getElementById("debrief-status");
    const again = document.getElementById("debrief-replay");
    if (again && !again.dataset.wired) {
      again.dataset.wired = "1";
      again.addEventListener("click", () => walk(shared, board, status));
    }
    walk(shared, board, status);
  }

  return { run };
})();
