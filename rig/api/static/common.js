"use strict";
// What the console's pages share: the element lookup, the operator's token (kept in the
// browser's storage, sent as a bearer token), the page's log, and the API calls.

const $ = (id) => document.getElementById(id);
const LOG_LINES = 300;

function token() { return localStorage.getItem("capsule-rig-token") || ""; }
$("token").value = token();
$("token").addEventListener("change", (e) => { localStorage.setItem("capsule-rig-token", e.target.value.trim()); });

function headers(extra) {
  const h = Object.assign({}, extra || {});
  if (token()) h["Authorization"] = "Bearer " + token();
  return h;
}

function log(text, cls) {
  const li = document.createElement("li");
  li.textContent = new Date().toLocaleTimeString() + "  " + text;
  if (cls) li.className = cls;
  const list = $("log");
  list.insertBefore(li, list.firstChild);
  while (list.children.length > LOG_LINES) list.removeChild(list.lastChild);
}

async function api(method, path, body, extraHeaders) {
  const response = await fetch(path, { method, body, headers: headers(extraHeaders) });
  let data = null;
  const type = response.headers.get("content-type") || "";
  if (type.includes("json")) data = await response.json();
  if (!response.ok) {
    const message = data && data.message ? data.message : response.status + " " + response.statusText;
    throw new Error(message);
  }
  return data;
}

async function act(label, method, path, body, extraHeaders) {
  try {
    const data = await api(method, path, body, extraHeaders);
    log(label + ": ok");
    return data;
  } catch (err) {
    log(label + ": " + err.message, "fault");
    return null;
  }
}

function fmt(value, digits) {
  return typeof value === "number" && isFinite(value) ? value.toFixed(digits) : "–";
}

async function followEvents(onEvent) {
  // /events as server-sent events, each to onEvent(kind, data); reconnects a second after a drop
  for (;;) {
    try {
      const response = await fetch("/events", { headers: headers({ Accept: "text/event-stream" }) });
      if (!response.ok || !response.body) throw new Error("events: " + response.status);
      const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
      let buffer = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer += value;
        let cut;
        while ((cut = buffer.indexOf("\n\n")) >= 0) {
          const block = buffer.slice(0, cut);
          buffer = buffer.slice(cut + 2);
          let kind = "message", data = "";
          for (const line of block.split("\n")) {
            if (line.startsWith("event:")) kind = line.slice(6).trim();
            else if (line.startsWith("data:")) data += line.slice(5).trim();
          }
          if (data) onEvent(kind, JSON.parse(data));
        }
      }
    } catch (err) {
      // reconnect below
    }
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
}
