/* JPAL-HA Lab: the questionnaire after the training (docs/study-protocol.md). The form is
 * rendered by the server from the study's items; this collects the values, says which item
 * needs an answer before sending, and shows the server's 422 next to the item it names
 * (POST /api/sessions/{token}/questionnaire; a repeat is harmless). */
"use strict";

window.JpalPages.questionnaire = (function () {
  const $ = (id) => document.getElementById(id);

  function valueOf(fieldset) {
    const type = fieldset.dataset.type;
    if (type === "text") {
      const text = fieldset.querySelector("textarea").value.trim();
      return text ? text : null;
    }
    if (type === "tlx") {
      const input = fieldset.querySelector("input[type=range]");
      return input.dataset.untouched === "1" ? null : Number(input.value);
    }
    const checked = fieldset.querySelector("input[type=radio]:checked");
    return checked ? Number(checked.value) : null;
  }

  // The reasons the server names per item (app/services/participant/protocol/questionnaire.py, marked there
  // for the catalogue): one is shown in the page's language by matching it against these.
  const REASONS = [
    "this questionnaire has no such item",
    "this item needs an answer",
    "a text is expected",
    "at most %(n)s characters of text",
    "a whole number from %(low)s to %(high)s is expected",
  ];

  function translatedReason(reason) {
    for (const message of REASONS) {
      const parts = message.split(/%\((\w+)\)s/); // text, name, text, ...
      const texts = parts.filter((_part, i) => i % 2 === 0).map((text) => text.replace(/[.*+?^${}()|[\]\\]/g, "\\$&"));
      const found = new RegExp("^" + texts.join("(.+?)") + "$").exec(reason.trim());
      if (!found) continue;
      const params = {};
      parts.forEach((name, i) => {
        if (i % 2 === 1) params[name] = found[(i + 1) / 2];
      });
      return t(message, params);
    }
    return reason;
  }

  function setError(fieldset, text) {
    const error = $("q-error-" + fieldset.dataset.item);
    fieldset.classList.toggle("has-error", Boolean(text));
    if (!error) return;
    error.textContent = text || "";
    error.hidden = !text;
  }

  const SLIDER_KEYS = ["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", "Home", "End", "PageUp", "PageDown"];

  /** A TLX slider shows no value (and no thumb) until the participant sets one; then any value
   * counts, the midpoint too: a click or tap anywhere on the track sets the value under it, and
   * the first arrow key shows the thumb where it starts (the midpoint) without moving it, so that
   * 50 is one key press away as every other value is. */
  function wireSliders(form) {
    for (const input of form.querySelectorAll("input[type=range]")) {
      const output = input.parentNode.querySelector("output");
      const touched = () => {
        input.dataset.untouched = "0";
        if (output) output.textContent = input.value;
        input.setAttribute("aria-valuetext", input.value);
      };
      input.addEventListener("input", touched);
      input.addEventListener("change", touched);
      input.addEventListener("pointerup", touched);
      input.addEventListener("keydown", (e) => {
        if (!SLIDER_KEYS.includes(e.key)) return;
        if (input.dataset.untouched === "1") e.preventDefault(); // set where it is: the midpoint
        // after the browser has moved it; the change event also clears the item's error
        setTimeout(() => input.dispatchEvent(new Event("change", { bubbles: true })), 0);
      });
    }
  }

  function run(shared) {
    const form = $("questionnaire-form");
    const message = $("questionnaire-message");
    const submitButton = $("questionnaire-submit");
    wireSliders(form);
    const answered = (e) => {
      const fieldset = e.target.closest(".q-item");
      if (fieldset && valueOf(fieldset) !== null) setError(fieldset, "");
    };
    form.addEventListener("input", answered);
    form.addEventListener("change", answered);
    form.addEventListener("pointerup", answered);
    shared.focusFirst($("view-questionnaire"));
    return new Promise((resolve) => {
      let busy = false;
      form.addEventListener("submit", async (e) => {
        e.preventDefault();
        if (busy) return;
        const answers = {};
        let first = null;
        for (const fieldset of form.querySelectorAll(".q-item")) {
          const value = valueOf(fieldset);
          const missing = value === null && fieldset.dataset.required === "1";
          setError(fieldset, missing ? t("Please answer this question.") : "");
          if (missing && !first) first = fieldset;
          answers[fieldset.dataset.item] = value;
        }
        if (first) {
          showMessage(t("Some questions still need an answer."));
          first.scrollIntoView({ block: "center" });
          const input = first.querySelector("input, textarea");
          if (input) input.focus({ preventScroll: true });
          return;
        }
        busy = true;
        submitButton.disabled = true;
        const res = await shared.send("POST", "/questionnaire", { answers });
        busy = false;
        submitButton.disabled = false;
        if (res.status === 200 && res.data) {
          resolve(res.data);
          return;
        }
        const detail = (res.data && res.data.detail) || "";
        let named = 0;
        for (const match of detail.matchAll(/item "([a-z0-9_]+)": ([^;]+)/g)) {
          const fieldset = $("q-" + match[1]);
          if (!fieldset) continue;
          setError(fieldset, t("This answer is not valid: %(reason)s", { reason: translatedReason(match[2]) }));
          named += 1;
        }
        showMessage(
          named
            ? t("Some answers are not valid. Please check the questions marked.")
            : detail
              ? t("The answers could not be saved: %(detail)s", { detail })
              : t("The answers could not be saved. Please try again.")
        );
      });
    });

    function showMessage(text) {
      message.textContent = text;
      message.hidden = false;
    }
  }

  return { run };
})();
