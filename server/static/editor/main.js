// The editor page: connects the bridge, lists the graphs, opens one on the canvas.
import { Bridge, decodeFrame } from "./ws.js";

const params = new URLSearchParams(location.search);
const token = params.get("token");
const wsUrl = params.get("ws") || `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/`;

const state = { graph: null, nodes: {}, runs: 0, lastRun: null };
const fabflow = { decodeFrame, state, ready: false };
window.fabflow = fabflow;

const bridge = new Bridge(wsUrl, { token });
fabflow.bridge = bridge;

function setStatus(text, cls = "") {
  const el = document.getElementById("status");
  el.textContent = text;
  el.className = `status ${cls}`;
}

async function listGraphs() {
  const reply = await bridge.request({ type: "list_graphs" });
  const ul = document.getElementById("graphs");
  ul.textContent = "";
  for (const g of reply.graphs || []) {
    const li = document.createElement("li");
    li.dataset.graph = g.name;
    li.textContent = g.name;
    li.title = g.error ? g.error : (g.description || g.title || g.name);
    if (g.error) li.classList.add("error");
    ul.appendChild(li);
  }
  return reply.graphs || [];
}

async function start() {
  try {
    const hello = await bridge.connect();
    setStatus(`connected (protocol ${hello.version})`, "ok");
    bridge.addEventListener("close", () => setStatus("connection lost, reconnecting…", "bad"));
    bridge.addEventListener("hello", (e) => setStatus(`connected (protocol ${e.detail.version})`, "ok"));
    fabflow.graphs = await listGraphs();
    fabflow.ready = true;
  } catch (err) {
    setStatus(`not connected: ${err.message}`, "bad");
    throw err;
  }
}

fabflow.started = start();
