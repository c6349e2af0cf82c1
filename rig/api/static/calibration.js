"use strict";
// Coil calibration page: starts the guided coil acquisition (POST /acquisitions/coil), follows it
// through /events (acquisition: its status; balance: the live reading), shows the prompt with its
// Confirm button, cancels it, and shows the fit and its plot once it has completed.

const FINAL = ["completed", "cancelled", "failed"];
const state = { id: null, status: null, plotFor: null };

function withUncertainty(value, u, unit) {
  // as calibration.result.format_value: digits matched to the uncertainty; a value known to
  // better than 1e-10 (a given coil dimension, a computed resistance) as a plain number
  const shown = unit === "1" ? "" : " " + unit;
  if (!(u > 0) || !isFinite(u) || u < Math.abs(value) * 1e-10) return String(+value.toPrecision(10)) + shown;
  const digits = Math.max(2 - Math.floor(Math.log10(u)), 0);
  return value.toFixed(digits) + " ± " + u.toFixed(digits) + shown;
}

// "2:30:2" (inclusive start:stop:step) and/or "2,5,9" → numbers, as capsule-rig calibrate --positions reads them
function parseValues(text, name) {
  const values = [];
  for (const part of text.split(",").map((s) => s.trim()).filter((s) => s)) {
    const bits = part.split(":").map((s) => s.trim());
    if (bits.length === 1) {
      const v = Number(part);
      if (!isFinite(v) || part === "") throw new Error(name + ": " + part + " is not a number");
      values.push(v);
      continue;
    }
    const [start, stop, step] = bits.map(Number);
    if (bits.length !== 3 || ![start, stop, step].every(isFinite)) throw new Error(name + ": " + part + " is neither a number nor start:stop:step");
    if (!(step > 0)) throw new Error(name + ": step must be > 0 in " + part);
    if (stop < start) throw new Error(name + ": empty range " + part + " (stop < start)");
    const count = Math.floor((stop - start) / step + 1e-9) + 1;
    for (let i = 0; i < count; i++) values.push(+(start + step * i).toFixed(9));
  }
  if (!values.length) throw new Error(name + ": give at least one value");
  return values;
}

function showReading(reading) {
  const box = $("reading-box");
  if (!reading) { $("reading").textContent = "–"; $("reading-stable").textContent = "–"; box.dataset.stable = "none"; return; }
  if (reading.error) {
    $("reading-stable").textContent = "balance: " + reading.error;
    box.dataset.stable = "error";
    return;
  }
  $("reading").textContent = fmt(reading.reading_g, 4);
  $("reading-stable").textContent = reading.stable ? "stable" : "dynamic";
  box.dataset.stable = String(reading.stable);
}

function stepText(progress) {
  const step = progress.step;
  if (!step) return "every reading taken";
  const what = step.current_A ? step.polarity + fmt(step.current_A, 3) + " A" : "zero (0 A), leads " + step.polarity;
  return "reading " + (step.index + 1) + " of " + progress.readings_total + ": position " + (progress.position_index + 1)
    + " of " + progress.positions_total + " (" + step.position_mm + " mm), " + what;
}

function show(status) {
  state.id = status.id;
  state.status = status;
  const badge = $("acq-state");
  badge.textContent = status.state;
  badge.dataset.state = status.state;
  $("acq-line").textContent = status.id + ": balance " + status.balance + "; supply " + status.supply;
  const p = status.progress;
  $("acq-progress").max = Math.max(1, p.readings_total);
  $("acq-progress").value = p.rows_written;
  $("acq-progress-text").textContent = p.rows_written + " / " + p.readings_total + " rows written";
  $("acq-step").textContent = stepText(p);
  if (status.reading) showReading(status.reading);
  $("prompt-box").hidden = !status.prompt;
  if (status.prompt) {
    $("prompt-text").textContent = status.prompt.message;
    $("confirm").dataset.prompt = status.prompt.id;
  }
  $("cancel").disabled = !["running", "waiting"].includes(status.state);
  $("start").disabled = ["running", "waiting", "cancelling"].includes(status.state);
  $("data-link").hidden = false;
  $("data-link").href = status.data_url;
  $("acq-error").textContent = status.error || "";
  $("messages").replaceChildren(...status.messages.slice().reverse().map((message) => {
    const li = document.createElement("li");
    li.textContent = message;
    if (message === status.error) li.className = "fault";
    return li;
  }));
  showFit(status);
}

function showFit(status) {
  const fit = status.fit;
  if (!fit) {
    $("fit-headline").textContent = status.state === "fitting" ? "fitting the readings…" : "–";
    $("fit-estimates").replaceChildren();
    $("fit-saved").textContent = "";
    return;
  }
  const r = fit.result;
  const [low, high] = r.interval95;
  $("fit-headline").textContent = r.name + " = " + withUncertainty(r.value, r.uncertainty, r.unit)
    + "   (95 %: " + low.toPrecision(7) + " … " + high.toPrecision(7) + ")"
    + (r.adequate ? "" : "; adequate: false (" + r.adequacy_reason + ")");
  $("fit-estimates").replaceChildren(...Object.entries(r.estimates).slice(1).flatMap(([name, e]) => {
    const dt = document.createElement("dt");
    dt.textContent = name;
    const dd = document.createElement("dd");
    dd.textContent = withUncertainty(e.value, e.uncertainty, e.unit);
    return [dt, dd];
  }));
  $("fit-saved").textContent = "merged into " + fit.saved_to + " (applies " + fit.applies + ")";
  if (status.plot_url && state.plotFor !== status.id) {
    state.plotFor = status.id;
    loadPlot(status.plot_url);
  }
}

async function loadPlot(url) {
  try {
    const response = await fetch(url, { headers: headers(), cache: "no-store" });
    if (response.status !== 200) throw new Error(response.status + " " + response.statusText);
    const img = $("fit-plot");
    const old = img.src;
    img.src = URL.createObjectURL(await response.blob());
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
  } catch (err) {
    state.plotFor = null;
    log("plot: " + err.message, "fault");
  }
}

function follow(id) {
  if (id !== state.id) {
    state.plotFor = null;
    $("fit-plot").removeAttribute("src");
    showReading(null);
  }
  state.id = id;
}

async function refresh() {
  try {
    if (state.id) { show(await api("GET", "/acquisitions/" + encodeURIComponent(state.id))); return; }
    const all = await api("GET", "/acquisitions");
    if (all.length) { follow(all[0].id); show(all[0]); }
  } catch (err) {
    $("acq-state").textContent = "unreachable";
  }
}

function onEvent(kind, data) {
  switch (kind) {
    case "acquisition":
      follow(data.id);
      show(data);
      return;
    case "balance":
      if (data.acquisition_id === state.id) showReading(data);
      return;
    case "stop":
      log("emergency stop: " + data.message, data.stopped ? "" : "fault");
      refresh();
      return;
    case "fault":
      log("FAULT: " + data.message, "fault");
      return;
    default:
      return;
  }
}

function plan() {
  const number = (id) => Number($(id).value);
  const body = {
    positions_mm: parseValues($("positions").value, "positions"),
    currents_A: parseValues($("currents").value, "currents"),
    repeats: number("repeats"),
    reverse: $("reverse").checked,
    voltage_limit_V: number("voltage-limit"),
    stable_timeout_s: number("stable-timeout"),
    balance_url: $("balance-url").value.trim(),
    balance_protocol: $("balance-protocol").value,
    balance_baud: number("balance-baud"),
  };
  const supply = $("supply-url").value.trim();
  if (supply) body.supply_url = supply;
  return body;
}

$("acq-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  let body;
  try { body = plan(); } catch (err) { log(err.message, "fault"); return; }
  const query = new URLSearchParams();
  if ($("magnet-position").value.trim()) query.set("magnet_position_mm", $("magnet-position").value.trim());
  const path = "/acquisitions/coil" + (query.toString() ? "?" + query.toString() : "");
  const data = await act("start", "POST", path, JSON.stringify(body), { "Content-Type": "application/json" });
  if (data) { follow(data.id); show(data); }
});

$("confirm").addEventListener("click", async () => {
  if (!state.id) return;
  const prompt = Number($("confirm").dataset.prompt);
  const data = await act("confirmed: " + $("prompt-text").textContent, "POST",
    "/acquisitions/" + encodeURIComponent(state.id) + "/confirm", JSON.stringify({ prompt }), { "Content-Type": "application/json" });
  if (data) show(data);
});

$("cancel").addEventListener("click", async () => {
  if (!state.id) return;
  const data = await act("cancel", "POST", "/acquisitions/" + encodeURIComponent(state.id) + "/cancel");
  if (data) show(data);
});

$("stop").addEventListener("click", async () => {
  const button = $("stop");
  button.classList.remove("done");
  const data = await act("EMERGENCY STOP", "POST", "/rig/stop");
  if (data) button.classList.add("done");
  refresh();
});

refresh();
setInterval(() => { if (!state.status || !FINAL.includes(state.status.state)) refresh(); }, 2000);
followEvents(onEvent);
