/* JPAL-HA Lab: a small island board for the protocol's pages (practice, debrief), drawn with
 * static/grid.js: the terrain, one agent and the arrows of a question. */
"use strict";

window.JpalBoard = (function () {
  const { CELL, FREE, setAttrs, svg, clearLayer, drawCell, drawAgent, drawArrow } = window.JpalGrid;
  const PAD = 20;

  /** Draw `grid` (the state's grid) into the <svg> `root`; returns the board's layers. */
  function draw(root, grid) {
    while (root.firstChild) root.removeChild(root.firstChild);
    setAttrs(root, {
      viewBox: `${-PAD} ${-PAD} ${grid.cols * CELL + 2 * PAD} ${grid.rows * CELL + 2 * PAD}`,
      preserveAspectRatio: "xMidYMid meet",
    });
    const terrain = svg("g", { class: "terrain" }, root);
    for (let r = 0; r < grid.rows; r++) {
      for (let c = 0; c < grid.cols; c++) {
        drawCell(terrain, grid.cells[r] ? grid.cells[r][c] : FREE, c * CELL, r * CELL, CELL);
      }
    }
    return { root, overlay: svg("g", { class: "overlay" }, root), agents: svg("g", { class: "agent-layer" }, root) };
  }

  function placeAgent(board, pos, extraClass) {
    clearLayer(board.agents);
    const g = drawAgent(board.agents, CELL, extraClass || "");
    g.setAttribute("transform", `translate(${pos[1] * CELL + CELL / 2} ${pos[0] * CELL + CELL / 2})`);
    return g;
  }

  /** The arrows of a question (query JSON) at its position, labelled as on the training page. */
  function arrows(board, query) {
    clearLayer(board.overlay);
    if (query.kind === "hypothetical") {
      drawArrow(board.overlay, query.position, query.action.action, "? " + t(query.action.word), "hypothetical");
      return;
    }
    drawArrow(board.overlay, query.position, query.first.action, "1 " + t(query.first.word), "first");
    drawArrow(board.overlay, query.position, query.second.action, "2 " + t(query.second.word), "second");
  }

  return Object.freeze({ draw, placeAgent, arrows, clearLayer });
})();
