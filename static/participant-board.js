/* JPAL-HA Lab: the training page's board: the island grid, the agent on it, its moves (animated),
 * the splash and notices over the grid, and the legend's swatches on the instructions.
 *
 * Drawn with static/grid.js (loaded first); static/participant.js decides when to draw what.
 * create(elements) gives the board of one page: it keeps what it has drawn (the grid, the
 * agent's position) and touches only the grid's elements; what the rest of the page shows while
 * the agent moves (status, messages) it leaves to the hooks participant.js passes to animate().
 * Plain ES2020, no dependencies but static/grid.js; defines window.JpalParticipantBoard and nothing
 * else (no inline styles: CSP).
 */
"use strict";

window.JpalParticipantBoard = (function () {
  const { CELL, WALL, FREE, WATER, GOAL, setAttrs, svg, svgText, clearLayer, drawCell, drawAgent } = window.JpalGrid;

  const PAD = 20; // frame around the grid, in viewBox units
  const STEP_MS = 220; // duration of one move animation
  const STEP_PAUSE_MS = 60;
  const DROWN_PAUSE_MS = 1100;
  const GOAL_PAUSE_MS = 900;
  const ROWS_UNKNOWN = 7; // where a notice goes before any state came

  const reducedMotion =
    typeof window.matchMedia === "function" && window.matchMedia("(prefers-reduced-motion: reduce)").matches;

  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

  function samePos(a, b) {
    return Array.isArray(a) && Array.isArray(b) && a[0] === b[0] && a[1] === b[1];
  }

  function positionAgent(g, pos) {
    g.setAttribute(
      "transform",
      `translate(${pos[1] * CELL + CELL / 2} ${pos[0] * CELL + CELL / 2})`
    );
  }

  function tween(g, from, to, ms) {
    if (reducedMotion || ms <= 0) {
      positionAgent(g, to);
      return Promise.resolve();
    }
    return new Promise((resolve) => {
      const t0 = performance.now();
      let done = false;
      const frame = (t) => {
        if (done) return;
        const k = Math.min(1, Math.max(0, (t - t0) / ms));
        const e = k < 0.5 ? 2 * k * k : 1 - Math.pow(-2 * k + 2, 2) / 2;
        positionAgent(g, [from[0] + (to[0] - from[0]) * e, from[1] + (to[1] - from[1]) * e]);
        if (k < 1) {
          requestAnimationFrame(frame);
        } else {
          done = true;
          resolve();
        }
      };
      requestAnimationFrame(frame);
      // Safety net if frames are throttled (background tab); no-op once the tween is done.
      setTimeout(() => {
        if (done) return;
        done = true;
        positionAgent(g, to);
        resolve();
      }, ms + 400);
    });
  }

  function describeGrid(agentPos, earlier) {
    if (!agentPos) return t("Island map");
    const where = { row: agentPos[0] + 1, column: agentPos[1] + 1 };
    return earlier
      ? t("Island map. Earlier, the agent was at row %(row)s, column %(column)s.", where)
      : t("Island map. The agent is at row %(row)s, column %(column)s.", where);
  }

  /** The board of the page whose elements are el = {grid (the <svg>), earlier, gridNotice}. */
  function create(el) {
    const body = document.body;
    let gridKey = ""; // the grid drawn (its JSON)
    let agentPos = null; // [row, col] currently drawn (float during animation)

    const overlay = () => document.getElementById("grid-overlay");
    const agentLayer = () => document.getElementById("grid-agent");

    /** Draw the grid (the state's grid JSON), unless it is the one already drawn. */
    function build(grid) {
      const rows = grid.rows;
      const cols = grid.cols;
      const key = JSON.stringify(grid);
      if (key === gridKey && el.grid.firstChild) return;
      gridKey = key;
      const root = el.grid;
      while (root.firstChild) root.removeChild(root.firstChild);
      setAttrs(root, {
        viewBox: `${-PAD} ${-PAD} ${cols * CELL + 2 * PAD} ${rows * CELL + 2 * PAD}`,
        preserveAspectRatio: "xMidYMid meet",
      });
      svg("rect", {
        x: -PAD / 2,
        y: -PAD / 2,
        width: cols * CELL + PAD,
        height: rows * CELL + PAD,
        rx: PAD / 2,
        class: "grid-frame",
        id: "grid-frame",
      }, root);
      const terrain = svg("g", { class: "terrain" }, root);
      for (let r = 0; r < rows; r++) {
        for (let c = 0; c < cols; c++) {
          const kind = grid.cells[r] ? grid.cells[r][c] : FREE;
          drawCell(terrain, kind, c * CELL, r * CELL, CELL);
        }
      }
      svg("g", { class: "overlay", id: "grid-overlay" }, root);
      svg("g", { class: "agent-layer", id: "grid-agent" }, root);
    }

    function placeAgent(pos, extraClass) {
      const layer = agentLayer();
      clearLayer(layer);
      if (!pos) return null;
      const g = drawAgent(layer, CELL, extraClass);
      agentPos = [pos[0], pos[1]];
      positionAgent(g, pos);
      return g;
    }

    /** The grid's aria-label: where the agent is (or, for a question about earlier, was). */
    function label(pos, earlier) {
      el.grid.setAttribute("aria-label", describeGrid(pos, earlier));
    }

    function setEarlier(on) {
      el.earlier.hidden = !on;
      el.grid.classList.toggle("is-earlier", on);
      body.classList.toggle("is-earlier", on);
    }

    /** "The robot shows the position": the agent is not drawn for a current-state question. */
    function hideAgentForRobot() {
      clearLayer(agentLayer());
      el.grid.setAttribute("aria-label", t("The island. The robot on the floor shows where the agent is."));
    }

    /** A large notice over the grid, on the half away from `pos` so the agent stays visible. */
    function showGridNotice(text, tone, pos, rows) {
      if (!el.gridNotice) return;
      const place = pos && pos[0] < rows / 2 ? "bottom" : "top";
      el.gridNotice.textContent = text || "";
      el.gridNotice.className = `grid-notice grid-notice-${tone || "info"} grid-notice-${place}`;
      el.gridNotice.hidden = !text;
    }

    function drawSplash(pos) {
      const layer = overlay();
      if (!layer) return;
      const cx = pos[1] * CELL + CELL / 2;
      const cy = pos[0] * CELL + CELL / 2;
      const g = svg("g", { class: "splash" }, layer);
      svg("circle", { cx, cy, r: CELL * 0.46, class: "splash-ring" }, g);
      svgText("!", { x: cx + CELL * 0.3, y: cy - CELL * 0.22, class: "splash-mark", "font-size": CELL * 0.4 }, g);
    }

    /** A drowning or the goal, told over the grid and by page.showMessage, then a pause. */
    async function showOutcome(g, m, pos, rows, page) {
      if (m.drowned) {
        g.classList.add("agent-drowned");
        drawSplash(pos);
        page.showMessage(t("The agent fell into the water!"), "danger");
        showGridNotice(t("The agent fell into the water!"), "danger", pos, rows);
        await sleep(DROWN_PAUSE_MS);
        showGridNotice("", undefined, undefined, rows);
      } else if (m.goal) {
        g.classList.add("agent-goal");
        page.showMessage(t("Reached the goal!"), "success");
        showGridNotice(t("Reached the goal!"), "success", pos, rows);
        await sleep(GOAL_PAUSE_MS);
        showGridNotice("", undefined, undefined, rows);
      } else {
        await sleep(STEP_PAUSE_MS);
      }
    }

    /** Animate the agent's moves (the API's move JSON). `current` is the state on screen (null
     * before the first), `next` the one the moves lead to; page = {showMoving(), showSteps(n),
     * showMessage(text, tone)}: what the rest of the page says while the agent moves. */
    async function animate(moves, current, next, page) {
      clearLayer(overlay());
      setEarlier(false);
      if (!moves.length) return;
      page.showMoving();
      const state = current || next;
      const rows = current && current.grid ? current.grid.rows : ROWS_UNKNOWN;
      let pos = moves[0].from || (state && state.agent) || agentPos;
      let g = placeAgent(pos, "");
      let steps = state && state.episode_steps !== undefined ? Number(state.episode_steps) : null;
      for (const m of moves) {
        if (!m || !Array.isArray(m.to)) continue;
        if (Array.isArray(m.from) && !samePos(m.from, pos)) {
          pos = m.from;
          g = placeAgent(pos, "");
        }
        await tween(g, pos, m.to, STEP_MS);
        pos = m.to;
        agentPos = [pos[0], pos[1]];
        label(pos, false);
        if (steps !== null) {
          steps += 1;
          page.showSteps(steps);
        }
        await showOutcome(g, m, pos, rows, page);
      }
    }

    return Object.freeze({
      build,
      overlay,
      clearOverlay: () => clearLayer(overlay()),
      placeAgent,
      label,
      setEarlier,
      hideAgentForRobot,
      animate,
    });
  }

  // ---- legend (instructions) ------------------------------------------------------------------

  /** Fill each legend swatch (<span class="legend-swatch" data-swatch="wall|water|...">). */
  function drawLegend() {
    for (const span of document.querySelectorAll(".legend-swatch[data-swatch]")) {
      const kind = span.dataset.swatch;
      const root = svg("svg", { viewBox: "0 0 100 100", class: "swatch", "aria-hidden": "true", focusable: "false" });
      if (kind === "wall") drawCell(root, WALL, 0, 0, 100);
      else if (kind === "water") drawCell(root, WATER, 0, 0, 100);
      else if (kind === "goal") drawCell(root, GOAL, 0, 0, 100);
      else if (kind === "road") drawCell(root, FREE, 0, 0, 100);
      else if (kind === "agent") {
        drawCell(root, FREE, 0, 0, 100);
        const g = drawAgent(root, 100, "");
        g.setAttribute("transform", "translate(50 50)");
      } else if (kind === "arrows") {
        drawCell(root, FREE, 0, 0, 100);
        const g = svg("g", { class: "arrow arrow-first" }, root);
        const pts = "88,50 64,35 64,65";
        svg("line", { x1: 12, y1: 50, x2: 66, y2: 50, class: "arrow-halo" }, g);
        svg("polygon", { points: pts, class: "arrow-head-halo" }, g);
        svg("line", { x1: 12, y1: 50, x2: 66, y2: 50, class: "arrow-shaft" }, g);
        svg("polygon", { points: pts, class: "arrow-head" }, g);
        svgText("1", { x: 30, y: 34, class: "arrow-label", "font-size": 30 }, root);
      }
      span.appendChild(root);
    }
  }

  return Object.freeze({ create, drawLegend, samePos });
})();
