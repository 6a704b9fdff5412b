// HaSD labeling page: shows one pair at a time, posts each answer at once (the server stores it
// before replying), so a closed tab or a crash loses nothing already answered.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const NAME_RE = /^[A-Za-z0-9_.@ -]{1,64}$/;
  const KEYS = { ArrowLeft: "left", "1": "left", ArrowRight: "right", "2": "right",
                 ArrowDown: "equal", e: "equal", E: "equal", "=": "equal", s: "skip", S: "skip" };
  let state = null;
  let busy = false;
  let pollTimer = null;

  function annotator() { return $("annotator").value.trim(); }

  function showError(msg) {
    const el = $("error");
    el.textContent = msg || "";
    el.hidden = !msg;
  }

  function setBusy(b) {
    busy = b;
    document.querySelectorAll("button").forEach((btn) => {
      btn.disabled = b || (btn.dataset.choice && (!state || state.done));
    });
    $("btn-undo").disabled = b || !state || !state.last;
  }

  function render(s) {
    state = s;
    document.body.dataset.qid = s.query ? String(s.query.qid) : "";
    $("progress").textContent = s.answered + " / " + s.total;
    $("bar").max = s.total; $("bar").value = s.answered;
    $("labels").textContent = String(s.labels);
    $("qid").textContent = s.query ? String(s.query.qid) : "-";
    $("info").textContent = s.env + ", segments of " + s.segment + " steps, " + s.mine + " answers by " + s.annotator;
    $("pair").hidden = s.done;
    $("done").hidden = !s.done;
    if (s.query) {
      $("img-left").src = s.query.left;
      $("img-right").src = s.query.right;
    }
    if (s.prefetch) { new Image().src = s.prefetch.left; new Image().src = s.prefetch.right; }
    setBusy(false);
    // Nothing left to label: poll, so a live training run's next batch shows up by itself.
    if (pollTimer) { clearTimeout(pollTimer); pollTimer = null; }
    if (s.done) pollTimer = setTimeout(() => { if (!busy) load(); }, 2000);
  }

  async function call(method, url, body) {
    const opts = { method: method, headers: {}, cache: "no-store" };
    if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    const r = await fetch(url, opts);
    const data = await r.json().catch(() => ({ error: "bad response (" + r.status + ")" }));
    if (!r.ok) throw new Error(data.error || ("HTTP " + r.status));
    return data;
  }

  async function run(method, url, body, note) {
    if (busy) return;
    const name = annotator();
    if (!NAME_RE.test(name)) { showError("annotator: 1-64 letters, digits, space, _ . @ -"); return; }
    setBusy(true);
    try {
      const s = await call(method, url, body);
      showError("");
      render(s);
      if (note) $("status").textContent = note(s);
    } catch (e) {
      showError(String(e.message || e) + " - not saved; try again");
      setBusy(false);
      if (String(e.message || e).indexOf("query set has changed") >= 0) load();
    }
  }

  function load() {
    const name = annotator();
    if (!name) {  // no name given or remembered: the server's --annotator
      return call("GET", "/api/state").then((s) => { $("annotator").value = s.annotator; render(s); },
                                             (e) => showError(String(e.message || e)));
    }
    return run("GET", "/api/state?annotator=" + encodeURIComponent(name));
  }

  function answer(choice) {
    if (!state || !state.query || state.done) return;
    const qid = state.query.qid;
    run("POST", "/api/answer", { annotator: annotator(), qid: qid, choice: choice, set: state.set },
        () => "saved: " + choice + " for query " + qid);
  }

  function undo() {
    if (!state || !state.last) return;
    const last = state.last;
    run("POST", "/api/undo", { annotator: annotator() },
        () => "undone: " + last.choice + " for query " + last.qid);
  }

  document.addEventListener("DOMContentLoaded", () => {
    const saved = window.localStorage.getItem("hasd-annotator");
    const url = new URL(window.location.href);
    $("annotator").value = url.searchParams.get("annotator") || saved || "";
    $("annotator").addEventListener("change", () => {
      if (NAME_RE.test(annotator())) window.localStorage.setItem("hasd-annotator", annotator());
      load();
    });
    document.querySelectorAll("button[data-choice]").forEach((btn) => {
      btn.addEventListener("click", () => answer(btn.dataset.choice));
    });
    $("btn-undo").addEventListener("click", undo);
    document.addEventListener("keydown", (ev) => {
      if (ev.target && ev.target.tagName === "INPUT") return;
      if (ev.altKey || ev.metaKey) return;
      if ((ev.key === "z" && ev.ctrlKey) || ev.key === "u" || ev.key === "U" || ev.key === "Backspace") {
        ev.preventDefault(); undo(); return;
      }
      if (ev.ctrlKey) return;
      const choice = KEYS[ev.key];
      if (choice) { ev.preventDefault(); answer(choice); }
    });
    load();
  });
})();
