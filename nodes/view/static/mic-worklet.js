// kagura: the microphone's samples off the audio thread, in blocks of about 10 ms (mic.js sends them).
"use strict";
class KaguraMic extends AudioWorkletProcessor {
  constructor() {
    super();
    // a whole number of 128-sample render quanta, about 10 ms: the latency the block adds
    this.size = Math.max(128, Math.round(sampleRate / 100 / 128) * 128);
    this.buf = new Float32Array(this.size);
    this.n = 0;
  }
  process(inputs) {
    const ch = inputs[0] && inputs[0][0];
    if (ch) {
      let i = 0;
      while (i < ch.length) {
        const k = Math.min(ch.length - i, this.size - this.n);
        this.buf.set(ch.subarray(i, i + k), this.n);
        this.n += k; i += k;
        if (this.n === this.size) {
          this.port.postMessage(this.buf, [this.buf.buffer]);
          this.buf = new Float32Array(this.size);
          this.n = 0;
        }
      }
    }
    return true;
  }
}
registerProcessor("kagura-mic", KaguraMic);
