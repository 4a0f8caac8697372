// Clock sync off the page's main thread (docs/xr.md, "The WebSocket").
//
// The page estimates the controller's clock from sync round trips and keeps the offset of
// the shortest (NTP's rule). On the main thread a reply waits until the render loop lets
// go of the thread: up to a whole frame in a headset's browser or in headless Chromium,
// which made every round trip a frame long and the offset wrong by half of it. This
// worker has a thread of its own and a connection of its own (/clock, which answers only
// sync), so its round trips are the network's. It posts each round trip to the page as
// {c, s, t1} (sent, the controller's time, received; seconds, Unix), which the page
// weighs against its own.
const nowS = () => (performance.timeOrigin + performance.now()) / 1000;

const BURST = 8; // syncs per burst, BURST_GAP_MS apart (the shortest of them wins)
const BURST_GAP_MS = 25;
const EVERY_MS = 5000; // one burst this often once synced (200 ms until then)

let url = null;
let ws = null;
let bestRtt = null;
let timer = null;

function connect() {
  ws = new WebSocket(url);
  ws.onopen = () => burst(0);
  ws.onmessage = (ev) => {
    const t1 = nowS();
    const msg = JSON.parse(ev.data);
    if (msg.type !== "sync") return;
    // Every reply goes to the page, which keeps the smallest round trip (and one up to
    // 1.5x it) of its own and the worker's; this worker keeps the smallest only to pace
    // its bursts. (Filtering here too dropped every reply of a loaded machine after one
    // quick round trip, so the page heard from the worker once in several bursts.)
    const rtt = t1 - msg.c;
    bestRtt = bestRtt === null ? rtt : Math.min(bestRtt, rtt);
    postMessage({ c: msg.c, s: msg.s, t1 });
  };
  ws.onclose = () => {
    clearTimeout(timer);
    setTimeout(connect, 1000);
  };
}

function burst(i) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  ws.send(JSON.stringify({ type: "sync", c: nowS() }));
  timer = setTimeout(() => burst(i + 1 < BURST ? i + 1 : 0), i + 1 < BURST ? BURST_GAP_MS : bestRtt === null ? 200 : EVERY_MS);
}

onmessage = (ev) => {
  if (url === null && ev.data && ev.data.url) {
    url = ev.data.url;
    connect();
  }
};
