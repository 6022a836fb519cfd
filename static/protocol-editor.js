/* JPAL-HA Lab dashboard: the protocol editor of the study form (new study and edit page).
 *
 * Progressive enhancement over the protocol's JSON textarea, which stays the exchange format
 * (docs/study-protocol.md): the pages switched on or off, the consent and debrief texts with
 * their Markdown rendered as participants will see them, and the questionnaire's items as rows
 * (kind, id, text, points, labels, options, required) added, moved and removed. Every edit
 * rewrites the JSON; typing in the JSON redraws the editor. The server checks the JSON as you type
 * (POST /dashboard/api/protocol/check) and its messages, the study form's, are shown; its
 * rendered Markdown is the participant pages' renderer (raw HTML shown as text).
 *
 * The editor changes only what the experimenter changes: the JSON's other fields, and their
 * order, are kept, so a protocol read in and written out is the same JSON.
 * Experimenter-only page: English text.
 */
"use strict";

(function () {
  const textarea = document.getElementById("protocol");
  if (!textarea) return;
  const PAGES = ["consent", "instructions", "practice", "questionnaire", "debrief"];
  const PAGE_NAMES = { consent: "Consent", instructions: "Instructions", practice: "Practice round", questionnaire: "Questionnaire", debrief: "Debrief" };
  const KINDS = { likert: "Likert scale", nasa_tlx: "NASA-TLX (six subscales)", choice: "Choice", text: "Free text" };
  const csrfField = document.querySelector('input[name="csrf_token"]');
  const csrf = csrfField ? csrfField.value : document.body.dataset.csrf || "";

  let model = {};
  let checkTimer = null;
  let checkNumber = 0;

  // ---- building blocks ----------------------------------------------------------------------

  function el(tag, attributes, children) {
    const node = document.createElement(tag);
    for (const [name, value] of Object.entries(attributes || {})) {
      if (name === "text") node.textContent = value;
      else if (value === true) node.setAttribute(name, "");
      else if (value !== false && value !== null && value !== undefined) node.setAttribute(name, String(value));
    }
    for (const child of children || []) node.appendChild(child);
    return node;
  }

  function field(id, label, control, hint) {
    const box = el("div", { class: "field" }, [el("label", { for: id, text: label }), control]);
    if (hint) box.appendChild(el("p", { class: "hint", id: id + "-hint", text: hint }));
    return box;
  }

  // ---- the model and the JSON ---------------------------------------------------------------

  function readJson() {
    const text = textarea.value.trim();
    if (!text) return {};
    const parsed = JSON.parse(text);
    return parsed && typeof parsed === "object" && !Array.isArray(parsed) ? parsed : null;
  }

  function writeJson() {
    textarea.value = Object.keys(model).length ? JSON.stringify(model, null, 2) : "";
    scheduleCheck();
  }

  function items() {
    return Array.isArray(model.questionnaire) ? model.questionnaire : [];
  }

  function pageOn(name) {
    if (model.pages && typeof model.pages[name] === "boolean") return model.pages[name];
    if (name === "consent") return Boolean((model.consent_text || "").trim());
    if (name === "debrief") return Boolean((model.debrief_text || "").trim());
    if (name === "questionnaire") return items().length > 0;
    return name === "instructions";
  }

  function required(item) {
    return typeof item.required === "boolean" ? item.required : item.type !== "text";
  }

  function newItem(kind, number) {
    const id = "item" + number;
    if (kind === "likert") return { type: "likert", id: id, text: "", points: 7, low: "", high: "" };
    if (kind === "choice") return { type: "choice", id: id, text: "", options: ["", ""] };
    if (kind === "text") return { type: "text", id: id, text: "", required: false, max_length: 500 };
    return { type: "nasa_tlx" };
  }

  // ---- the editor ---------------------------------------------------------------------------

  const editor = el("fieldset", { id: "protocol-editor", class: "protocol-editor" }, [
    el("legend", { text: "Protocol editor (writes the JSON below)" }),
  ]);
  const pagesBox = el("fieldset", { class: "field", id: "protocol-pages" }, [el("legend", { text: "Pages participants see" })]);
  const consentBox = el("div", { class: "markdown-edit" });
  const debriefBox = el("div", { class: "markdown-edit" });
  const itemsBox = el("div", { id: "protocol-items" });
  const status = el("div", { id: "protocol-status", class: "protocol-status", role: "status", "aria-live": "polite" });
  editor.append(pagesBox, consentBox, debriefBox,
    el("h2", { class: "editor-heading", id: "questionnaire-heading", text: "Questionnaire items" }), itemsBox);
  const addRow = el("div", { class: "row" });
  const addKind = el("select", { id: "protocol-add-kind" });
  for (const [kind, name] of Object.entries(KINDS)) addKind.appendChild(el("option", { value: kind, text: name }));
  const addButton = el("button", { type: "button", id: "protocol-add-item", text: "Add item" });
  addRow.append(el("label", { for: "protocol-add-kind", text: "New item's kind" }), addKind, addButton);
  editor.append(addRow, status);
  const jsonLabel = document.querySelector('label[for="protocol"]');
  (jsonLabel || textarea).before(editor);
  if (jsonLabel) jsonLabel.textContent = "Protocol as JSON (the exchange format; the editor above writes it, or type or paste it here)";

  const consentPreview = markdownField(consentBox, "consent_text", "Consent text (Markdown)");
  const debriefPreview = markdownField(debriefBox, "debrief_text", "Debrief text (Markdown)");

  for (const name of PAGES) {
    const box = el("input", { type: "checkbox", id: "page-" + name, "data-page": name });
    box.addEventListener("change", () => {
      model.pages = model.pages && typeof model.pages === "object" ? model.pages : {};
      model.pages[name] = box.checked;
      writeJson();
    });
    pagesBox.appendChild(el("div", { class: "check" }, [box, el("label", { for: "page-" + name, text: PAGE_NAMES[name] })]));
  }

  function markdownField(box, key, label) {
    const id = "protocol-" + key.replace("_", "-");
    const area = el("textarea", { id: id, rows: 5, spellcheck: "true", "aria-describedby": id + "-preview-title" });
    area.addEventListener("input", () => {
      model[key] = area.value;
      writeJson();
    });
    const preview = el("div", { class: "markdown-preview", id: id + "-preview" });
    box.append(field(id, label, area), el("p", { class: "hint", id: id + "-preview-title", text: "As participants will see it:" }), preview);
    return { area: area, preview: preview };
  }

  addButton.addEventListener("click", () => {
    if (!Array.isArray(model.questionnaire)) model.questionnaire = [];
    model.questionnaire.push(newItem(addKind.value, model.questionnaire.length + 1));
    writeJson();
    drawItems();
    const rows = itemsBox.querySelectorAll(".item-row");
    const last = rows[rows.length - 1];
    const first = last && (last.querySelector("input[type=text]") || last.querySelector("select"));
    if (first) {
      first.focus();
      if (first.select) first.select(); // the suggested id: typing replaces it
    }
  });

  function drawItems() {
    itemsBox.textContent = "";
    const list = items();
    if (!list.length) itemsBox.appendChild(el("p", { class: "hint", text: "No item: the questionnaire page is skipped." }));
    list.forEach((item, index) => itemsBox.appendChild(itemRow(item, index, list.length)));
  }

  function itemRow(item, index, count) {
    const number = index + 1;
    const prefix = "item-" + number + "-";
    const row = el("fieldset", { class: "item-row", "data-index": index }, [el("legend", { text: "Item " + number })]);
    const kind = el("select", { id: prefix + "kind" });
    for (const [value, name] of Object.entries(KINDS)) kind.appendChild(el("option", { value: value, text: name, selected: value === item.type }));
    kind.addEventListener("change", () => {
      const fresh = newItem(kind.value, number);
      if (item.id && fresh.id) fresh.id = item.id;
      if (item.text && "text" in fresh) fresh.text = item.text;
      model.questionnaire[index] = fresh;
      writeJson();
      drawItems();
      document.getElementById(prefix + "kind").focus();
    });
    row.appendChild(field(prefix + "kind", "Kind", kind));
    if (item.type !== "nasa_tlx") {
      row.appendChild(textInput(item, "id", prefix + "id", "Id (a-z, 0-9, _; a column of the data)"));
      row.appendChild(textInput(item, "text", prefix + "text", "Question"));
    }
    if (item.type === "likert") {
      const points = el("select", { id: prefix + "points" });
      for (const value of [5, 7]) points.appendChild(el("option", { value: value, text: value + " points", selected: (item.points || 7) === value }));
      points.addEventListener("change", () => {
        item.points = Number(points.value);
        writeJson();
      });
      row.appendChild(field(prefix + "points", "Points", points));
      row.appendChild(textInput(item, "low", prefix + "low", "Label of the lowest point"));
      row.appendChild(textInput(item, "high", prefix + "high", "Label of the highest point"));
    }
    if (item.type === "choice") {
      const options = el("textarea", { id: prefix + "options", rows: 3 });
      options.value = (item.options || []).join("\n");
      options.addEventListener("input", () => {
        item.options = options.value.split("\n");
        writeJson();
      });
      row.appendChild(field(prefix + "options", "Options (one per line)", options));
    }
    if (item.type === "text") {
      const longest = el("input", { type: "number", id: prefix + "max-length", min: 1, max: 2000 });
      longest.value = item.max_length === undefined ? "" : String(item.max_length);
      longest.addEventListener("input", () => {
        const value = Number(longest.value);
        if (longest.value.trim() === "") delete item.max_length;
        else item.max_length = Number.isInteger(value) ? value : longest.value;
        writeJson();
      });
      row.appendChild(field(prefix + "max-length", "Longest answer (characters)", longest));
    }
    const mandatory = el("input", { type: "checkbox", id: prefix + "required", checked: required(item) });
    mandatory.addEventListener("change", () => {
      item.required = mandatory.checked;
      writeJson();
    });
    row.appendChild(el("div", { class: "check" }, [mandatory, el("label", { for: prefix + "required", text: "An answer is required" })]));
    const actions = el("div", { class: "row item-actions" });
    actions.appendChild(moveButton("up", index, index === 0));
    actions.appendChild(moveButton("down", index, index === count - 1));
    const remove = el("button", { type: "button", class: "item-remove", "aria-label": "Remove item " + number, text: "Remove" });
    remove.addEventListener("click", () => {
      model.questionnaire.splice(index, 1);
      writeJson();
      drawItems();
      const next = itemsBox.querySelector(".item-row select") || addKind;
      next.focus();
    });
    actions.appendChild(remove);
    row.appendChild(actions);
    return row;
  }

  function textInput(item, key, id, label) {
    const input = el("input", { type: "text", id: id, maxlength: key === "text" ? 500 : 100 });
    input.value = item[key] === undefined ? "" : String(item[key]);
    input.addEventListener("input", () => {
      item[key] = input.value;
      writeJson();
    });
    return field(id, label, input);
  }

  function moveButton(direction, index, disabled) {
    const number = index + 1;
    const button = el("button", {
      type: "button",
      class: "item-move",
      "data-direction": direction,
      "aria-label": "Move item " + number + " " + direction,
      text: direction === "up" ? "Move up" : "Move down",
      disabled: disabled,
    });
    button.addEventListener("click", () => {
      const target = direction === "up" ? index - 1 : index + 1;
      const list = model.questionnaire;
      [list[index], list[target]] = [list[target], list[index]];
      writeJson();
      drawItems();
      const moved = itemsBox.querySelectorAll(".item-row")[target];
      const again = moved && moved.querySelector('.item-move[data-direction="' + direction + '"]:not([disabled])');
      (again || (moved && moved.querySelector(".item-move:not([disabled])")) || addKind).focus();
    });
    return button;
  }

  function draw() {
    for (const name of PAGES) document.getElementById("page-" + name).checked = pageOn(name);
    consentPreview.area.value = model.consent_text || "";
    debriefPreview.area.value = model.debrief_text || "";
    drawItems();
  }

  // ---- the server's check -------------------------------------------------------------------

  function scheduleCheck() {
    clearTimeout(checkTimer);
    checkTimer = setTimeout(check, 300);
  }

  async function check() {
    const number = ++checkNumber;
    let verdict;
    try {
      const response = await fetch("/dashboard/api/protocol/check", {
        method: "POST",
        headers: { "Content-Type": "application/json", Accept: "application/json", "X-CSRF-Token": csrf },
        body: JSON.stringify({ protocol: textarea.value }),
      });
      if (!response.ok) throw new Error("the server answered " + response.status);
      verdict = await response.json();
    } catch (error) {
      if (number === checkNumber) say(["The protocol could not be checked (" + error.message + "); it is checked when you save."], false);
      return;
    }
    if (number !== checkNumber) return; // an older answer than the text now
    consentPreview.preview.innerHTML = verdict.consent_html; // the server's safe rendering
    debriefPreview.preview.innerHTML = verdict.debrief_html;
    say(verdict.valid ? ["The protocol is valid."] : verdict.errors, verdict.valid);
  }

  function say(lines, valid) {
    status.textContent = "";
    status.className = "protocol-status " + (valid ? "valid" : "invalid");
    if (lines.length === 1) {
      status.appendChild(el("p", { text: (valid ? "" : "Protocol: ") + lines[0] }));
      return;
    }
    status.appendChild(el("p", { text: "Protocol: " + lines.length + " problems" }));
    const list = el("ul");
    for (const line of lines) list.appendChild(el("li", { text: line }));
    status.appendChild(list);
  }

  // While the JSON is not an object the editor can show, it is disabled (an edit there would
  // overwrite what is being typed); the server's message says what is wrong.
  function fromJson() {
    let parsed = null;
    try {
      parsed = readJson();
    } catch (error) {
      parsed = null;
    }
    editor.disabled = parsed === null;
    if (parsed) {
      model = parsed;
      draw();
    }
  }

  textarea.addEventListener("input", () => {
    fromJson();
    scheduleCheck();
  });

  const example = document.getElementById("example-protocol");
  if (example) {
    const useExample = el("button", { type: "button", id: "protocol-use-example", text: "Start from the example" });
    useExample.addEventListener("click", () => {
      textarea.value = example.textContent;
      fromJson();
      scheduleCheck();
      document.getElementById("page-consent").focus();
    });
    addRow.appendChild(useExample);
  }

  fromJson();
  if (textarea.value.trim()) scheduleCheck();
})();
