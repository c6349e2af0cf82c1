"use strict";
// Operator console: polls /rig, follows /events, drives campaigns, draws v_avg against the model
// and, once a campaign has finished, its comparison with the model (/campaigns/{id}/comparison).

const FINAL = ["completed", "aborted", "failed", "stopped"];
const state = { rig: null, campaignId: null, campaign: null, modelKey: null, model: [], frameBusy: false,
  trace: { trial: null, points: [] },
  comparison: null, comparisonFor: null };

function showRig(rig) {
  state.rig = rig;
  const badge = $("rig-state");
  badge.textContent = rig.state;
  badge.dataset.state = rig.state;
  $("backend").textContent = rig.backend;
  const supply = rig.supply || {};
  $("supply-output").textContent = supply.output_on === true ? "ON" : supply.output_on === false ? "off" : "–";
  $("supply-voltage").textContent = fmt(supply.voltage_V, 2);
  $("supply-current").textContent = fmt(supply.current_A, 3);
  $("supply-age").textContent = fmt(supply.age_s, 1);
  $("pwm-state").textContent = rig.pwm && rig.pwm.state ? rig.pwm.state : "–";
  $("devices").textContent = (rig.devices || []).map((d) => d.role + ": " + d.identity).join("; ") || "–";
  if (rig.active_campaign_id && rig.active_campaign_id !== state.campaignId) followCampaign(rig.active_campaign_id);
}

async function pollRig() {
  try { showRig(await api("GET", "/rig")); } catch (err) { $("rig-state").textContent = "unreachable"; }
}

function followCampaign(id) {
  state.campaignId = id;
  state.modelKey = null;
  state.model = [];
  state.comparison = null;
  state.comparisonFor = null;
  showVerdict(null, "");
  $("campaign-select").value = id;
  refreshCampaign();
}

async function refreshCampaignList() {
  try {
    const rows = await api("GET", "/campaigns?limit=20");
    const select = $("campaign-select");
    select.replaceChildren(...rows.map((r) => {
      const option = document.createElement("option");
      option.value = r.id;
      option.textContent = r.name + " — " + r.state + " (" + r.id + ")";
      return option;
    }));
    if (state.campaignId) select.value = state.campaignId;
  } catch (err) {
    log("campaigns: " + err.message, "fault");
  }
}

function showVerdict(comparison, text) {
  const line = $("verdict");
  if (!comparison) {
    line.textContent = text;
    line.dataset.agree = "none";
    line.title = "";
    return;
  }
  const word = comparison.agree ? "agrees" : "disagrees";
  line.textContent = comparison.dof
    ? "The campaign " + word + " with the model: χ²/dof = " + fmt(comparison.chi2_per_dof, 3) + " over " + comparison.dof + " setting(s)"
    : "No setting could be compared with the model";
  line.dataset.agree = comparison.dof ? String(comparison.agree) : "none";
  line.title = "criterion: " + comparison.criterion + "; model band: " + comparison.band;
}

async function refreshComparison(c) {
  if (!FINAL.includes(c.state) || state.comparisonFor === c.id) return;
  state.comparisonFor = c.id;
  showVerdict(null, "comparing with the model…");
  try {
    const data = await api("GET", "/campaigns/" + encodeURIComponent(c.id) + "/comparison");
    if (state.campaignId !== c.id) return;
    state.comparison = data;
    showVerdict(data);
  } catch (err) {
    if (state.campaignId === c.id) showVerdict(null, "comparison: " + err.message);
  }
  drawPlot();
}

async function refreshCampaign() {
  if (!state.campaignId) return;
  try {
    state.campaign = await api("GET", "/campaigns/" + encodeURIComponent(state.campaignId));
  } catch (err) {
    log("campaign: " + err.message, "fault");
    return;
  }
  const c = state.campaign;
  $("campaign-name").textContent = c.name + " (" + c.id + ")";
  $("campaign-state").textContent = c.state;
  $("campaign-state").dataset.state = c.state;
  $("progress").max = Math.max(1, c.progress.total);
  $("progress").value = c.progress.done;
  $("progress-text").textContent = c.progress.done + " / " + c.progress.total + " trials";
  for (const [key, url] of [["report-link", c.report_url], ["recording-link", c.recording_url]]) {
    $(key).hidden = !url;
    if (url) $(key).href = url;
  }
  await refreshModel(c);
  drawPlot();
  refreshComparison(c);
}

async function refreshModel(c) {
  const sweep = c.sweep;
  if (!sweep) return;
  const key = JSON.stringify(sweep);
  if (key === state.modelKey) return;
  state.modelKey = key;
  const query = new URLSearchParams({ parameter: sweep.parameter, start: sweep.start, stop: sweep.stop, points: 41 });
  for (const [name, value] of Object.entries(sweep.fixed)) query.set(name, value);
  try {
    const data = await api("GET", "/model/sweep?" + query.toString());
    state.model = data.points.filter((p) => p.velocity_mm_s !== null).map((p) => [p[sweep.parameter], p.velocity_mm_s]);
  } catch (err) {
    log("model curve: " + err.message, "fault");
  }
}

const SVG = "http://www.w3.org/2000/svg";
function el(name, attrs, text) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

function ticks(lo, hi, n) {
  const step = Math.pow(10, Math.floor(Math.log10((hi - lo) / n || 1)));
  const nice = [1, 2, 5, 10].map((m) => m * step).find((s) => (hi - lo) / s <= n) || step * 10;
  const out = [];
  for (let v = Math.ceil(lo / nice) * nice; v <= hi + nice * 1e-9; v += nice) out.push(+v.toFixed(10));
  return out;
}

function comparedSettings(c) {
  const compared = state.comparison && state.comparisonFor === c.id ? state.comparison.settings : [];
  return compared.filter((s) => typeof s[c.sweep.parameter] === "number");
}

function drawComparison(settings, param, sx, sy) {
  const band = $("model-band"), group = $("comparison");
  for (const s of settings) {
    const x = sx(s[param]);
    const [lo, hi] = s.model_band95_mm_s;
    band.appendChild(el("rect", { x: x - 12, width: 10, y: sy(hi), height: Math.max(1, sy(lo) - sy(hi)) }));
    const ym = sy(s.model_mm_s);
    group.appendChild(el("rect", { x: x - 10.5, y: ym - 3.5, width: 7, height: 7, class: "as-measured",
      transform: "rotate(45 " + (x - 7) + " " + ym + ")" }));
    const [clo, chi] = s.measured_ci95_mm_s;
    group.appendChild(el("line", { x1: x + 7, x2: x + 7, y1: sy(clo), y2: sy(chi) }));
    group.appendChild(el("rect", { x: x + 3.5, y: sy(s.measured_mean_mm_s) - 3.5, width: 7, height: 7, class: "mean" }));
  }
}

function drawPlot() {
  const c = state.campaign;
  const axes = $("plot-axes"), measured = $("measured"), curve = $("model-curve");
  axes.replaceChildren(); measured.replaceChildren(); curve.setAttribute("d", "");
  $("model-band").replaceChildren(); $("comparison").replaceChildren();
  if (!c || !c.sweep) return;
  const param = c.sweep.parameter;
  const points = c.trials.filter((t) => t.result && typeof t.result.velocity_mm_s === "number")
    .map((t) => [t.spec[param], t.result.velocity_mm_s, t.result.velocity_uncertainty_mm_s || 0]);
  const settings = comparedSettings(c);
  const xs = [c.sweep.start, c.sweep.stop].concat(points.map((p) => p[0]), state.model.map((p) => p[0]), settings.map((s) => s[param]));
  const ys = [0].concat(points.map((p) => p[1] + p[2]), points.map((p) => p[1] - p[2]), state.model.map((p) => p[1]),
    ...settings.map((s) => s.model_band95_mm_s.concat(s.measured_ci95_mm_s)));
  let [x0, x1] = [Math.min(...xs), Math.max(...xs)];
  let [y0, y1] = [Math.min(...ys), Math.max(...ys)];
  if (x1 === x0) { x0 -= 1; x1 += 1; }
  if (y1 === y0) { y1 += 1; }
  const pad = (y1 - y0) * 0.08; y0 -= pad; y1 += pad;
  const xpad = (x1 - x0) * 0.04; x0 -= xpad; x1 += xpad;
  const L = 60, R = 620, T = 15, B = 320;
  const sx = (x) => L + (x - x0) / (x1 - x0) * (R - L);
  const sy = (y) => B - (y - y0) / (y1 - y0) * (B - T);
  for (const v of ticks(x0, x1, 8)) {
    axes.appendChild(el("line", { x1: sx(v), x2: sx(v), y1: T, y2: B, class: "grid" }));
    axes.appendChild(el("text", { x: sx(v), y: B + 16, "text-anchor": "middle" }, String(v)));
  }
  for (const v of ticks(y0, y1, 6)) {
    axes.appendChild(el("line", { x1: L, x2: R, y1: sy(v), y2: sy(v), class: "grid" }));
    axes.appendChild(el("text", { x: L - 6, y: sy(v) + 4, "text-anchor": "end" }, String(v)));
  }
  axes.appendChild(el("line", { x1: L, x2: R, y1: B, y2: B, class: "axis" }));
  axes.appendChild(el("line", { x1: L, x2: L, y1: T, y2: B, class: "axis" }));
  axes.appendChild(el("text", { x: (L + R) / 2, y: 352, "text-anchor": "middle" }, param));
  axes.appendChild(el("text", { x: 14, y: (T + B) / 2, transform: "rotate(-90 14 " + (T + B) / 2 + ")", "text-anchor": "middle" }, "v_avg [mm/s]"));
  if (state.model.length) {
    curve.setAttribute("d", state.model.map((p, i) => (i ? "L" : "M") + sx(p[0]).toFixed(1) + " " + sy(p[1]).toFixed(1)).join(" "));
  }
  for (const [x, y, e] of points) {
    measured.appendChild(el("line", { x1: sx(x), x2: sx(x), y1: sy(y - e), y2: sy(y + e) }));
    measured.appendChild(el("circle", { cx: sx(x), cy: sy(y), r: 4, class: "point" }));
  }
  drawComparison(settings, param, sx, sy);
}

function addTracePoint(data) {
  const trace = state.trace;
  if (trace.trial !== data.trial) { trace.trial = data.trial; trace.points = []; }
  if (data.x_mm == null || data.t_s == null) return;
  trace.points.push([data.t_s, data.x_mm]);
  if (trace.points.length > 3000) trace.points.splice(0, trace.points.length - 3000);
  const ts = trace.points.map(p => p[0]), xs = trace.points.map(p => p[1]);
  const t0 = Math.min(...ts), t1 = Math.max(t0 + 1, ...ts);
  const x0 = Math.min(0, ...xs), x1 = Math.max(x0 + 0.1, ...xs);
  $("trace-line").setAttribute("points", trace.points.map(p =>
    (4 + 392 * (p[0] - t0) / (t1 - t0)).toFixed(1) + "," + (116 - 112 * (p[1] - x0) / (x1 - x0)).toFixed(1)).join(" "));
}

async function refreshFrame() {
  if (state.frameBusy) return;
  state.frameBusy = true;
  try {
    const response = await fetch("/rig/frame.jpg", { headers: headers(), cache: "no-store" });
    if (response.status === 200) {
      const url = URL.createObjectURL(await response.blob());
      const img = $("frame");
      const old = img.src;
      img.src = url;
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    }
  } catch (err) {
    // the next refresh tries again
  } finally {
    state.frameBusy = false;
  }
}

function onEvent(kind, data) {
  switch (kind) {
    case "position":
      $("position").textContent = "trial " + data.trial + ": x = " + fmt(data.x_mm, 3) + " mm at t = " + fmt(data.t_s, 2) + " s after the first pulse"
        + (data.velocity_mm_s == null ? "" : ", v = " + fmt(data.velocity_mm_s, 2) + " mm/s");
      if (data.live) {
        addTracePoint(data);
        refreshFrame();
      }
      return;
    case "supply":
      if (state.rig) showRig(Object.assign({}, state.rig, { supply: data }));
      return;
    case "campaign":
      if (data.id !== state.campaignId) followCampaign(data.id); else refreshCampaign();
      refreshCampaignList();
      log("campaign " + data.id + " " + data.state, data.state === "failed" ? "fault" : "");
      return;
    case "trial_started":
      log("trial " + data.trial + " started: T = " + fmt(data.period_ms, 2) + " ms, D = " + fmt(data.duty, 2) + ", P = " + fmt(data.force_mN, 2) + " mN");
      return;
    case "trial_finished":
      log("trial " + data.trial + " " + data.status + ": v_avg = " + fmt(data.velocity_mm_s, 2) + " mm/s (model " + fmt(data.model_velocity_mm_s, 2) + ")", data.status === "failed" ? "fault" : "");
      refreshCampaign();
      return;
    case "progress":
      $("progress").max = Math.max(1, data.total);
      $("progress").value = data.done;
      $("progress-text").textContent = data.done + " / " + data.total + " trials";
      return;
    case "trial_progress":
      $("progress-text").textContent = ($("progress").value || 0) + " / " + $("progress").max + " trials  (trial " + data.trial + ": " + fmt(data.elapsed_s, 1) + " / " + fmt(data.duration_s, 1) + " s)";
      return;
    case "stop":
      log("emergency stop: " + data.message, data.stopped ? "" : "fault");
      pollRig();
      return;
    case "fault":
      log("FAULT: " + data.message, "fault");
      pollRig();
      return;
    case "rig":
      pollRig();
      log("rig " + data.state);
      return;
    case "balance":
      return;
    case "acquisition":
      if (data.prompt || ["completed", "cancelled", "failed"].includes(data.state)) {
        log("coil acquisition " + data.id + " " + data.state + ": " + (data.prompt ? data.prompt.message : data.error || "fitted"),
          data.state === "failed" ? "fault" : "");
      }
      return;
    default:
      log(kind + " " + JSON.stringify(data));
  }
}

$("stop").addEventListener("click", async () => {
  const button = $("stop");
  button.classList.remove("done");
  const data = await act("EMERGENCY STOP", "POST", "/rig/stop");
  if (data) button.classList.add("done");
  pollRig();
});
$("connect").addEventListener("click", async () => { await act("connect", "POST", "/rig/connect"); pollRig(); });
$("disconnect").addEventListener("click", async () => { await act("disconnect", "POST", "/rig/disconnect"); pollRig(); });
for (const verb of ["pause", "resume", "abort"]) {
  $(verb).addEventListener("click", async () => {
    if (!state.campaignId) return;
    await act(verb, "POST", "/campaigns/" + encodeURIComponent(state.campaignId) + "/" + verb);
    refreshCampaign();
  });
}
$("control-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  if (!state.campaignId) { log("no campaign to control", "fault"); return; }
  const value = Number($("control-target").value);
  const body = { [$("control-unit").value]: value };
  await act("target " + value, "POST", "/campaigns/" + encodeURIComponent(state.campaignId) + "/control/target",
    JSON.stringify(body), { "Content-Type": "application/json" });
});
$("plan-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const file = $("plan-file").files[0];
  if (!file) { log("choose a plan file first", "fault"); return; }
  const form = new FormData();
  form.append("file", file, file.name);
  const data = await act("submit " + file.name, "POST", "/campaigns", form);
  if (data) followCampaign(data.id);
});

$("campaign-select").addEventListener("change", (e) => { if (e.target.value) followCampaign(e.target.value); });

async function followLatest() {
  try {
    const latest = await api("GET", "/campaigns?limit=1");
    if (latest.length && !state.campaignId) followCampaign(latest[0].id);
  } catch (err) {
    log("campaigns: " + err.message, "fault");
  }
}

pollRig();
refreshCampaignList();
followLatest();
setInterval(pollRig, 1000);
setInterval(refreshFrame, 500);
followEvents(onEvent);
