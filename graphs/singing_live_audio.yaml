kagura: 1
name: singing_live_audio
description: >
  Singing face (seed ch. 4) live for a new song without a score: the song information is
  estimated from the recording before the loop (audio.song_from_audio), the recording is
  played in real time as the microphone (audio.live_file), the causal model trained by
  graphs/singing_train_capture.yaml (21 ms behind the voice) turns each block into face frames (face.live_predict)
  and the performance is recorded as a validated UsdSkel stage when the loop ends.
params:
  voice:   {default: song.wav, doc: "the singing voice played live"}
  model:   {default: out/singing/model_singer_live.npz, doc: "a model written by face.save_model: the causal one singing_train_capture.yaml writes (model_<singer>.npz works too, 0.155 s behind)"}
  loop:    {default: false, doc: "play the voice over and over (stop with Ctrl-C or --duration)"}
  usd:     {default: singing/live_song.usda, doc: "stage the performance is recorded to (under the output folder)"}
nodes:
  song_audio: {type: audio.load, params: {path: "${voice}"}}
  song:    {type: audio.song_from_audio, inputs: {audio: song_audio.audio}}
  model:   {type: face.load_model, params: {path: "${model}"}}
  rig:     {type: face.demo_rig}
  voice:   {type: audio.live_file, params: {path: "${voice}", loop: "${loop}"}}
  face:    {type: face.live_predict, inputs: {model: model.model, block: voice.block, song: song.song}}
  record:  {type: face.record_live, inputs: {frame: face.frame, rig: rig.rig, song: song.song},
            params: {path: "${usd}"}}
  check:   {type: usd.validate, inputs: {stage: record.stage}}
outputs:
  stage: record.stage
  recording: record.report
  report: check.report
