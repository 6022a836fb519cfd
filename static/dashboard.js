/* JPAL-HA Lab dashboard: the "Copy" button of the new-links page (#copy-links copies #new-links).
 * Plain ES2020, no inline handlers (CSP: script-src 'self'). */
"use strict";

(function () {
  const button = document.getElementById("copy-links");
  const area = document.getElementById("new-links");
  const feedback = document.getElementById("copy-feedback");
  if (!button || !area) return;

  function say(text) {
    if (feedback) feedback.textContent = text;
  }

  function copyBySelection() {
    area.focus();
    area.select();
    try {
      return document.execCommand("copy");
    } catch (error) {
      return false;
    }
  }

  button.addEventListener("click", () => {
    const text = area.value;
    if (navigator.clipboard && window.isSecureContext) {
      navigator.clipboard.writeText(text).then(
        () => say("Copied."),
        () => say(copyBySelection() ? "Copied." : "Select the links and copy them by hand."),
      );
    } else {
      say(copyBySelection() ? "Copied." : "Select the links and copy them by hand.");
    }
  });
})();
