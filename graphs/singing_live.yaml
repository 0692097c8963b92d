kagura: 1
name: singing_live
description: >
  Singing face (seed ch. 4) live: a voice recording played in real time stands in for a
  microphone (audio.live_file), the trained model turns each audio block into face frames
  (face.live_predict: the causal model, 21 ms behind the voice; its frames equal its offline
  prediction; docs/singing_face.md "A causal live model"), and
  the performance is recorded as a validated UsdSkel stage when the loop ends. Defaults read
  the files graphs/singing_train.yaml writes: run `make demo` (or `kagura run
  graphs/singing_train.yaml`) first, then `kagura live graphs/singing_live.yaml --fast`.
params:
  voice: {default: out/singing/demo/aiko_song_b.wav, doc: "the singing voice played live (written by singing_train.yaml: run make demo first)"}
  score: {default: out/singing/demo/song_b.mid, doc: "the song's MIDI score (written by singing_train.yaml: run make demo first)"}
  model: {default: out/singing/model_aiko_live.npz, doc: "a model written by face.save_model: the causal one singing_train.yaml writes (run make demo first); model_aiko.npz works too, 0.155 s behind"}
  loop:  {default: false, doc: "play the voice over and over (stop with Ctrl-C or --duration)"}
  usd:   {default: singing/live_aiko_song_b.usda, doc: "stage the performance is recorded to (under the output folder)"}
nodes:
  score:   {type: audio.read_midi, params: {path: "${score}"}}
  model:   {type: face.load_model, params: {path: "${model}"}}
  rig:     {type: face.demo_rig}
  voice:   {type: audio.live_file, params: {path: "${voice}", loop: "${loop}"}}
  face:    {type: face.live_predict, inputs: {model: model.model, block: voice.block, song: score.song}}
  record:  {type: face.record_live, inputs: {frame: face.frame, rig: rig.rig, song: score.song},
            params: {path: "${usd}"}}
  check:   {type: usd.validate, inputs: {stage: record.stage}}
outputs:
  stage: record.stage
  recording: record.report
  report: check.report
