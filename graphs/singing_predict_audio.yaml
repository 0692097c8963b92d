kagura: 1
name: singing_predict_audio
description: >
  Singing face (seed ch. 4) for a new song from its audio alone: the song information (melody
  notes, beat grid) is estimated from the voice (audio.song_from_audio), then the model trained
  by graphs/singing_train_capture.yaml predicts the face, written onto a face rig as a validated
  UsdSkel stage. With a score, use graphs/singing_predict.yaml instead.
params:
  voice:   {default: song.wav, doc: "the singing voice (WAV/FLAC/OGG/MP3)"}
  model:   {default: out/singing/model_singer.npz, doc: "a model written by face.save_model (singing_train_capture.yaml)"}
  usd:     {default: singing/song.usda, doc: "stage to write (under the output folder)"}
nodes:
  voice:   {type: audio.load, params: {path: "${voice}"}}
  song:    {type: audio.song_from_audio, inputs: {audio: voice.audio}}
  model:   {type: face.load_model, params: {path: "${model}"}}
  features: {type: face.singing_features, inputs: {model: model.model, audio: voice.audio, song: song.song}}
  lstm:    {type: face.lstm_predict, inputs: {model: model.model, features: features.features}}
  decode:  {type: face.nmf_decode, inputs: {model: model.model, activations: lstm.activations, mouth: features.mouth}}
  rig:     {type: face.demo_rig}
  write:   {type: face.write_animation, inputs: {animation: decode.animation, rig: rig.rig, song: song.song},
            params: {path: "${usd}"}}
  check:   {type: usd.validate, inputs: {stage: write.stage}}
outputs:
  stage: write.stage
  report: check.report
