/* JPAL-HA Lab dashboard: "Find representative seeds" on the study form.
 *
 * Asks /dashboard/api/seeds for the chosen algorithm, the form's setting and p-values (a bounded
 * search: at most 20 candidates, one at a time per server process), shows the ranked seeds, and
 * "Use as list" fills the seed policy with them. Experimenter-only page: English text.
 */
"use strict";

(function () {
  const button = document.getElementById("find-seeds");
  const results = document.getElementById("seed-results");
  if (!button || !results) return;

  function value(name) {
    const field = document.querySelector('[name="' + name + '"]');
    if (!field) return "";
    if (field.type === "radio") {
      const checked = document.querySelector('[name="' + name + '"]:checked');
      return checked ? checked.value : "";
    }
    return field.value;
  }

  function say(text) {
    results.textContent = text;
  }

  function showTable(data) {
    results.textContent = "";
    const summary = document.createElement("p");
    summary.textContent = data.optimal + " of " + data.candidates + " candidates found the optimal policy; closest to their means:";
    results.appendChild(summary);
    const table = document.createElement("table");
    table.className = "data";
    table.id = "seed-table";
    const head = table.createTHead().insertRow();
    for (const title of ["seed", "distance", "deaths", "btfqs", "recordings", "atfqs", "steps"]) {
      const th = document.createElement("th");
      th.textContent = title;
      head.appendChild(th);
    }
    const body = table.createTBody();
    for (const found of data.seeds) {
      const row = body.insertRow();
      for (const cell of [found.seed, found.distance, ...["deaths", "btfqs", "recordings", "atfqs", "steps"].map((n) => found.counters[n])]) {
        row.insertCell().textContent = String(cell);
      }
    }
    results.appendChild(table);
    if (data.seeds.length) {
      const use = document.createElement("button");
      use.type = "button";
      use.id = "use-seeds";
      use.textContent = "Use as list";
      use.addEventListener("click", () => {
        document.getElementById("seed_policy").value = data.seeds.length === 1 ? "fixed" : "list";
        document.getElementById("seeds").value = data.seeds.map((s) => s.seed).join(", ");
      });
      results.appendChild(use);
    }
  }

  button.addEventListener("click", async () => {
    const params = new URLSearchParams({
      algorithm: document.getElementById("seed_algorithm").value,
      setting: value("setting") || "conservative",
      p_btfq: value("p_btfq"),
      p_rec: value("p_rec"),
      p_atfq: value("p_atfq"),
      candidates: document.getElementById("seed_candidates").value || "10",
      top: "3",
    });
    button.disabled = true;
    say("Simulating the candidate seeds…");
    try {
      const response = await fetch("/dashboard/api/seeds?" + params.toString(), { headers: { Accept: "application/json" } });
      const data = await response.json().catch(() => ({}));
      if (!response.ok) say("The search failed: " + (data.detail || "HTTP " + response.status));
      else showTable(data);
    } catch (error) {
      say("The search failed: the server did not answer.");
    } finally {
      button.disabled = false;
    }
  });
})();
