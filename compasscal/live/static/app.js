/* compasscal live page: one websocket for updates, buttons that POST to the API. No external resources. */
"use strict";

(function () {
  var token = document.querySelector('meta[name="compasscal-token"]').getAttribute("content");
  var q = "?token=" + encodeURIComponent(token);
  var view = new View3D(document.getElementById("view3d"));
  var centres = [], counts = [], lastState = null, updates = 0, socket = null, retry = null;
  window.compasscalLive = {updates: function () { return updates; }, state: function () { return lastState; }};

  function $(id) { return document.getElementById(id); }
  function fmt(v, digits) {
    if (v === null || v === undefined) return "–";
    if (typeof v !== "number") return String(v);
    return Number(v.toPrecision(digits || 4)).toString();
  }
  function setText(id, text) { var el = $(id); if (el.textContent !== text) el.textContent = text; }

  function cellLayer() {
    view.setLayer("cells", centres, function (i) { return counts[i] > 0 ? "#3ccf6e" : "#59636d"; }, 7);
  }

  function render(s) {
    lastState = s;
    var verdict = $("verdict");
    verdict.className = "verdict " + s.state;
    verdict.setAttribute("data-state", s.state);
    setText("verdict", s.verdict);
    setText("state", s.state);
    setText("samples", String(s.samples));
    setText("kept", String(s.samples_kept));
    setText("rate", fmt(s.input_rate_hz, 3));
    setText("coverage", s.coverage_pct === null ? "–" : s.coverage_pct.toFixed(0));
    setText("attitude", s.attitude_coverage_pct === null ? "" : "(attitudes: " + s.attitude_coverage_pct.toFixed(0) + " %)");
    setText("missing", s.missing.length ? s.missing.join(", ") : "none");
    var fit = s.fit;
    setText("model", s.model ? s.model : (fit && fit.preview ? "sphere (preview, not accepted)" : "–"));
    if (fit && !fit.preview) {
      var p = fit.predicted_heading_error_deg;
      setText("heading", fmt(p.level, 3) + " deg level, " + fmt(p.tilt30, 3) + " deg at 30 deg tilt (limit " +
              fmt(s.max_heading_error_deg, 3) + ")");
      setText("scatter", fmt(fit.field_scatter_pct, 3) + " % of F");
      setText("matrix", fit.matrix.map(function (r) {
        return r.map(function (v) { return (v >= 0 ? " " : "") + v.toFixed(5); }).join("  ");
      }).join("\n"));
    } else {
      setText("heading", "–");
      setText("scatter", "–");
      setText("matrix", "–");
    }
    setText("field", fit ? fmt(fit.field_strength, 5) + " " + fit.units : "–");
    setText("offset", fit ? fit.offset.map(function (v) { return fmt(v, 5); }).join(", ") + " " + fit.units : "–");
    var src = s.source;
    setText("source", src.status + (src.malformed_lines ? " · " + src.malformed_lines + " malformed line(s)" : ""));
    setText("refit", s.refit.count + " refits, last " + fmt(s.refit.seconds * 1000, 3) + " ms on " +
            s.samples_fitted + " samples");
    setText("reason", s.state === "good" ? "" : s.reason);
    var list = $("warnings"), shown = JSON.stringify(s.warnings);
    if (list.getAttribute("data-shown") !== shown) {  // rebuilt only when the warnings change
      list.setAttribute("data-shown", shown);
      while (list.firstChild) list.removeChild(list.firstChild);
      s.warnings.forEach(function (w) { var li = document.createElement("li"); li.textContent = w; list.appendChild(li); });
    }
    $("save").disabled = !s.can_save;
    var exports = document.querySelectorAll("button.export");
    for (var i = 0; i < exports.length; i++) exports[i].disabled = !(s.state === "good" && s.output);
    $("save").title = s.output ? "write " + s.output : "start compasscal live with -o FILE to save";
  }

  function points(p) {
    if (p.kept) {
      view.setLayer("raw", p.kept.raw, "#e0a040", 2);
      view.setLayer("cal", p.kept.cal, "#7cc7ff", 2);
    }
    if (p.recent) {
      view.setLayer("trail", p.recent.cal, "#ffffff", 3);
      var last = p.recent.cal.length ? [p.recent.cal[p.recent.cal.length - 1]] : [];
      view.setLayer("now", last, "#ff4060", 9);
    }
    if (p.cells) { counts = p.cells; cellLayer(); }
  }

  function connect() {
    var scheme = location.protocol === "https:" ? "wss://" : "ws://";
    socket = new WebSocket(scheme + location.host + "/ws" + q);
    socket.onmessage = function (e) {
      var m = JSON.parse(e.data);
      if (m.type === "cells") { centres = m.centres; cellLayer(); return; }
      if (m.type === "update") { updates++; render(m.state); points(m.points); }
    };
    socket.onclose = function () {
      setText("verdict", "connection to compasscal live lost: reconnecting…");
      $("verdict").className = "verdict refused";
      if (!retry) retry = setTimeout(function () { retry = null; connect(); }, 1000);
    };
  }

  function post(path, params, done) {
    var xhr = new XMLHttpRequest();
    xhr.open("POST", path + q + params);
    xhr.onload = function () {
      var body = {};
      try { body = JSON.parse(xhr.responseText); } catch (err) { body = {error: xhr.responseText}; }
      done(xhr.status, body);
    };
    xhr.onerror = function () { done(0, {error: "no answer from compasscal live"}); };
    xhr.send();
  }
  function message(text, ok) { var m = $("message"); m.textContent = text; m.className = "message " + (ok ? "ok" : "error"); }

  $("save").addEventListener("click", function () {
    post("api/save", "", function (status, body) {
      if (status === 200) message("saved to " + body.path, true); else message(body.error || "not saved", false);
    });
  });
  var exports = document.querySelectorAll("button.export");
  for (var i = 0; i < exports.length; i++) {
    exports[i].addEventListener("click", function (e) {
      var fmtName = e.target.getAttribute("data-format");
      post("api/export", "&format=" + encodeURIComponent(fmtName), function (status, body) {
        if (status === 200) {
          message(fmtName + " written to " + body.path + (body.warnings.length ? " (" + body.warnings.join("; ") + ")" : ""), true);
        } else {
          message(body.error || "not exported", false);
        }
      });
    });
  }
  $("reset").addEventListener("click", function () {
    post("api/reset", "", function (status) { message(status === 200 ? "all samples forgotten" : "reset failed", status === 200); });
  });
  ["raw", "cal", "cells"].forEach(function (name) {
    $("show-" + name).addEventListener("change", function (e) { view.show(name, e.target.checked); });
  });
  connect();
})();
