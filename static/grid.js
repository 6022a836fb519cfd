/* JPAL-HA Lab: the island grid as SVG, shared by the participant page and the dashboard's replay.
 *
 * One vocabulary for both pages: the cell kinds (the board encoding of docs/algorithm.md §1.1),
 * the four moves (§1.2: index -> row/column step and compass word), the viewBox size of a cell,
 * small SVG helpers and the pictures of a cell, the agent and a labelled move arrow.
 * Loaded before the page's own script; it defines window.JpalGrid and nothing else.
 * Plain ES2020, no dependencies, no inline styles (CSP).
 */
"use strict";

window.JpalGrid = (function () {
  const SVG_NS = "http://www.w3.org/2000/svg";
  const CELL = 100; // viewBox units per grid cell

  // Cell kinds, as the server sends them in grid.cells.
  const WALL = 0;
  const FREE = 1;
  const AGENT = 2;
  const WATER = 3;
  const GOAL = 4;

  // Actions: 0 UP (North), 1 DOWN (South), 2 LEFT (West), 3 RIGHT (East).
  const DELTAS = [
    [-1, 0],
    [1, 0],
    [0, -1],
    [0, 1],
  ];
  // The page's language where static/messages.js is loaded (the participant page), else English
  // (the dashboard's replay).
  const t = typeof window.t === "function" ? window.t : (text) => text;
  const WORDS = [t("North"), t("South"), t("West"), t("East")];

  // ---- SVG helpers ----------------------------------------------------------------------------

  function setAttrs(node, attrs) {
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
    return node;
  }

  function svg(tag, attrs, parent) {
    const node = setAttrs(document.createElementNS(SVG_NS, tag), attrs || {});
    if (parent) parent.appendChild(node);
    return node;
  }

  function svgText(content, attrs, parent) {
    const node = svg("text", attrs, parent);
    node.textContent = content;
    return node;
  }

  function clearLayer(layer) {
    if (!layer) return;
    while (layer.firstChild) layer.removeChild(layer.firstChild);
  }

  /** The viewBox point at the centre of the cell at [row, col]. */
  function centre(pos) {
    return [pos[1] * CELL + CELL / 2, pos[0] * CELL + CELL / 2];
  }

  /** The CSS name of a cell kind: wall, water, goal or road. */
  function kindName(kind) {
    return kind === WALL ? "wall" : kind === WATER ? "water" : kind === GOAL ? "goal" : "road";
  }

  // ---- pictures -------------------------------------------------------------------------------

  /** Draw one terrain cell of the given kind with its top-left corner at (x, y), size s. */
  function drawCell(parent, kind, x, y, s) {
    const g = svg("g", { class: "cell" }, parent);
    if (kind === WALL) {
      g.classList.add("cell-wall");
      svg("rect", { x, y, width: s, height: s, class: "wall-bg" }, g);
      // Diagonal hatching (lines u + v = c clipped to the square).
      for (let i = 1; i <= 7; i++) {
        const c = (i * s) / 4;
        let x1;
        let y1;
        let x2;
        let y2;
        if (c <= s) {
          x1 = x;
          y1 = y + c;
          x2 = x + c;
          y2 = y;
        } else {
          x1 = x + c - s;
          y1 = y + s;
          x2 = x + s;
          y2 = y + c - s;
        }
        svg("line", { x1, y1, x2, y2, class: "wall-hatch" }, g);
      }
    } else if (kind === WATER) {
      g.classList.add("cell-water");
      svg("rect", { x, y, width: s, height: s, class: "water-bg" }, g);
      const w = s * 0.19;
      for (const fy of [0.3, 0.55, 0.8]) {
        const d =
          `M ${x + s * 0.12} ${y + s * fy} q ${w / 2} ${-s * 0.09} ${w} 0` +
          ` t ${w} 0 t ${w} 0 t ${w} 0`;
        svg("path", { d, class: "water-wave" }, g);
      }
    } else if (kind === GOAL) {
      g.classList.add("cell-goal");
      svg("rect", { x, y, width: s, height: s, class: "goal-bg" }, g);
      const px = x + s * 0.3;
      svg("line", { x1: px, y1: y + s * 0.16, x2: px, y2: y + s * 0.86, class: "goal-pole" }, g);
      svg(
        "polygon",
        {
          points: `${px},${y + s * 0.16} ${x + s * 0.76},${y + s * 0.31} ${px},${y + s * 0.46}`,
          class: "goal-flag",
        },
        g
      );
      svgText("G", { x: x + s * 0.66, y: y + s * 0.84, class: "goal-label", "font-size": s * 0.34 }, g);
    } else {
      g.classList.add("cell-road");
      svg("rect", { x, y, width: s, height: s, class: "road-bg" }, g);
    }
    svg("rect", { x, y, width: s, height: s, class: "cell-border" }, g);
    return g;
  }

  /** Draw the agent centred at (0, 0); the caller positions it with a transform. */
  function drawAgent(parent, s, extraClass) {
    const g = svg("g", { class: "agent" + (extraClass ? " " + extraClass : "") }, parent);
    svg("circle", { cx: 0, cy: 0, r: s * 0.32, class: "agent-body" }, g);
    svgText("A", { x: 0, y: s * 0.115, class: "agent-label", "font-size": s * 0.34 }, g);
    return g;
  }

  /** An arrow from the centre of `pos` in direction `action`, with a label (e.g. "1 North"). */
  function drawArrow(parent, pos, action, label, variant) {
    const delta = DELTAS[action];
    if (!delta) return;
    const [dr, dc] = delta;
    const cx = pos[1] * CELL + CELL / 2;
    const cy = pos[0] * CELL + CELL / 2;
    const start = CELL * 0.36;
    const tip = CELL * 0.95;
    const head = CELL * 0.24;
    const half = CELL * 0.15;
    const sx = cx + dc * start;
    const sy = cy + dr * start;
    const tx = cx + dc * tip;
    const ty = cy + dr * tip;
    const bx = cx + dc * (tip - head);
    const by = cy + dr * (tip - head);
    // Perpendicular unit vector.
    const px = -dr;
    const py = dc;
    const g = svg("g", { class: "arrow arrow-" + variant }, parent);
    const shaft = { x1: sx, y1: sy, x2: bx, y2: by };
    const headPts =
      `${tx},${ty} ${bx + px * half},${by + py * half} ${bx - px * half},${by - py * half}`;
    svg("line", Object.assign({ class: "arrow-halo" }, shaft), g);
    svg("polygon", { points: headPts, class: "arrow-head-halo" }, g);
    svg("line", Object.assign({ class: "arrow-shaft" }, shaft), g);
    svg("polygon", { points: headPts, class: "arrow-head" }, g);

    // Label placement: rotate around the cell so two labels never collide
    // (North: left of the arrow, East: above, South: right, West: below).
    const fontSize = CELL * 0.2;
    const w = 14 + label.length * fontSize * 0.6;
    const h = fontSize * 1.45;
    let lx;
    let ly;
    if (dr === -1) {
      lx = cx - 20 - w / 2;
      ly = cy - CELL * 0.62;
    } else if (dr === 1) {
      lx = cx + 20 + w / 2;
      ly = cy + CELL * 0.62;
    } else if (dc === 1) {
      lx = cx + CELL * 0.36 + w / 2;
      ly = cy - 26 - h / 2;
    } else {
      lx = cx - CELL * 0.36 - w / 2;
      ly = cy + 26 + h / 2;
    }
    svg("rect", { x: lx - w / 2, y: ly - h / 2, width: w, height: h, rx: h / 3, class: "arrow-label-bg" }, g);
    svgText(label, { x: lx, y: ly + fontSize * 0.36, class: "arrow-label", "font-size": fontSize }, g);
  }

  return Object.freeze({
    SVG_NS, CELL, WALL, FREE, AGENT, WATER, GOAL, DELTAS, WORDS,
    setAttrs, svg, svgText, clearLayer, centre, kindName,
    drawCell, drawAgent, drawArrow,
  });
})();
