// kagura: the singer's microphone at the performer's page (kagura.nodes.view.mic).
// getUserMedia -> an AudioContext at the model's rate when the browser allows it (Chromium
// resamples the device; otherwise the page's own rate is announced and the server resamples)
// -> an AudioWorklet that posts each 128-sample render quantum (5.3 ms at 24 kHz) as int16 PCM
// behind a 12-byte header this script stamps (block number uint32, page time of the block's
// last sample float64 ms), sent up the page's WebSocket as it comes. The
// track ending, the MIC button or the page closing stops it: the server then fills silence
// and the pages show the neutral face.
"use strict";
(() => {
  const V = window.kaguraView;
  if (!V || V.audience) return;
  const btn = document.getElementById("mic");
  // a WebSocket that cannot drain is not sent more: the microphone's blocks are dropped (counted)
  const MAX_BUFFERED = 65536;
  const M = {
    wanted: null, sr: null, stream: null, ctx: null, node: null, seq: 0,
    stats: { state: "idle", blocks: 0, samples: 0, bytes: 0, dropped: 0, sr: null, error: null, starts: 0 },
  };
  window.kaguraMic = M;
  const auto = new URLSearchParams(location.search).get("mic") === "1";

  function show() {
    if (!btn) return;
    btn.hidden = !M.wanted;
    btn.classList.toggle("on", M.stats.state === "on");
    btn.textContent = M.stats.state === "on" ? "MIC ON" : M.stats.state === "error" ? "MIC ERROR" : "MIC";
    btn.title = M.stats.error || "";
  }

  function announce() {
    if (M.stats.state === "on") V.send(JSON.stringify({ mic: "on", sr: M.sr }));
  }

  V.onHello((h) => {
    M.wanted = h.mic_sr;
    show();
    if (M.stats.state === "on") announce(); // a reconnected socket: this page is the microphone again
    else if (auto && M.wanted && M.stats.state === "idle") start();
  });

  function onBlock(buf) {
    if (M.stats.state !== "on") return;
    const now = performance.now(), n = (buf.byteLength - 12) / 2, dv = new DataView(buf, 0, 12);
    dv.setUint32(0, M.seq++ >>> 0, true);
    dv.setFloat64(4, now, true);
    const ws = V.socket();
    if (!ws || ws.readyState !== 1 || ws.bufferedAmount > MAX_BUFFERED) { M.stats.dropped++; return; }
    ws.send(buf);
    M.stats.blocks++; M.stats.samples += n; M.stats.bytes += buf.byteLength;
  }

  async function start() {
    if (M.stats.state === "on" || M.stats.state === "starting") return;
    M.stats.state = "starting"; M.stats.error = null; show();
    try {
      const stream = await navigator.mediaDevices.getUserMedia({
        audio: { channelCount: 1, echoCancellation: false, noiseSuppression: false, autoGainControl: false } });
      let ctx;
      try { ctx = new AudioContext({ sampleRate: M.wanted || undefined, latencyHint: "interactive" }); }
      catch (e) { ctx = new AudioContext({ latencyHint: "interactive" }); }
      await ctx.audioWorklet.addModule("/static/mic-worklet.js");
      const src = ctx.createMediaStreamSource(stream);
      const node = new AudioWorkletNode(ctx, "kagura-mic", { numberOfInputs: 1, numberOfOutputs: 1, channelCount: 1 });
      const mute = ctx.createGain();
      mute.gain.value = 0; // pulled by the destination so the worklet runs; nothing is heard
      src.connect(node); node.connect(mute).connect(ctx.destination);
      node.port.onmessage = (e) => onBlock(e.data);
      if (ctx.state === "suspended") await ctx.resume();
      for (const tr of stream.getAudioTracks()) tr.addEventListener("ended", () => stop("track ended"));
      Object.assign(M, { stream, ctx, node, sr: ctx.sampleRate });
      M.stats.sr = ctx.sampleRate; M.stats.state = "on"; M.stats.starts++;
      announce();
    } catch (e) {
      M.stats.state = "error"; M.stats.error = String(e && e.message || e);
    }
    show();
  }

  function stop(why) {
    if (M.stats.state !== "on") return;
    M.stats.state = "idle"; M.stats.stopped = why || "stopped";
    V.send(JSON.stringify({ mic: "off" }));
    try { M.node.port.onmessage = null; M.node.disconnect(); } catch (e) { /* already gone */ }
    for (const tr of M.stream.getTracks()) tr.stop();
    M.ctx.close();
    show();
  }
  M.start = start; M.stop = stop;
  if (btn) btn.addEventListener("click", () => (M.stats.state === "on" ? stop("button") : start()));
  window.addEventListener("pagehide", () => stop("page closed"));
})();
