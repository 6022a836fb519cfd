/* JPAL-HA Lab: the consent page (docs/study-protocol.md). "I agree" or "I do not agree", each
 * stored with its time (POST /api/sessions/{token}/consent); a repeat is harmless. Buttons work
 * by touch, click and keyboard (Tab, Enter / Space). */
"use strict";

window.JpalPages.consent = {
  run(shared) {
    const agree = document.getElementById("consent-agree");
    const decline = document.getElementById("consent-decline");
    const message = document.getElementById("consent-message");
    shared.focusFirst(document.getElementById("view-consent"));
    return new Promise((resolve) => {
      let busy = false;
      const choose = async (choice) => {
        if (busy) return;
        busy = true;
        agree.disabled = decline.disabled = true;
        const res = await shared.send("POST", "/consent", { choice });
        if (res.status === 200 && res.data) {
          resolve(res.data);
          return;
        }
        message.textContent = t("Your choice could not be saved. Please try again.");
        message.hidden = false;
        busy = false;
        agree.disabled = decline.disabled = false;
      };
      agree.addEventListener("click", () => choose("agreed"));
      decline.addEventListener("click", () => choose("declined"));
    });
  },
};
