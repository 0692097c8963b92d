// kagura: the microphone's samples off the audio thread, one message per render quantum (mic.js sends them).
"use strict";
class KaguraMic extends AudioWorkletProcessor {
  constructor() {
    super();
    // one 128-sample render quantum (5.3 ms at 24 kHz), the least the audio thread hands over:
    // what a block adds to the latency is the wait for its last sample
    this.size = 128;
    this.newMessage();
  }
  newMessage() {
    // the whole WebSocket message, built here: 12 header bytes (mic.js stamps them), then int16
    // PCM, so the page sends this very buffer (transferred, not copied)
    this.buf = new ArrayBuffer(12 + 2 * this.size);
    this.pcm = new Int16Array(this.buf, 12);
    this.n = 0;
  }
  process(inputs) {
    const ch = inputs[0] && inputs[0][0];
    if (ch) {
      for (let i = 0; i < ch.length; i++) {
        const v = ch[i] > 1 ? 1 : ch[i] < -1 ? -1 : ch[i];
        this.pcm[this.n++] = Math.round(v * 32767);
        if (this.n === this.size) {
          this.port.postMessage(this.buf, [this.buf]);
          this.newMessage();
        }
      }
    }
    return true;
  }
}
registerProcessor("kagura-mic", KaguraMic);
