/* JPAL-HA Lab: participant-facing text in the page's language.
 *
 * t("English text", {name: value}) returns the translation the page gave in
 * <script type="application/json" id="ui-messages"> (app/web/messages.py), or the English
 * text itself, with its %(name)s parameters filled in. Every participant-facing string in
 * static/*.js goes through t(), so one catalogue translates the scripts and the templates.
 */
"use strict";

(function () {
  const element = document.getElementById("ui-messages");
  let messages = {};
  try {
    messages = element ? JSON.parse(element.textContent || "{}") : {};
  } catch (_error) {
    messages = {};
  }
  window.t = function (text, params) {
    const template = Object.prototype.hasOwnProperty.call(messages, text) ? messages[text] : text;
    if (!params) return template;
    return template.replace(/%\((\w+)\)s/g, (whole, name) =>
      Object.prototype.hasOwnProperty.call(params, name) ? String(params[name]) : whole
    );
  };
})();
