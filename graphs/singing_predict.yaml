kagura: 1
name: singing_predict
description: >
  Singing face (seed ch. 4) from a voice recording and its score: load a trained model, predict
  the face over the whole song (mouth from the mouth model, the rest and the head from the LSTM)
  and write it onto a face rig as a validated UsdSkel stage. The prediction is shown in its
  stages (the network's inputs and mouth weights, the LSTM's NMF activations, their decoding),
  each one swappable; face.predict_singing is the same in one node. Defaults use the files
  graphs/singing_train.yaml writes (run it first).
params:
  voice: {default: out/singing/demo/aiko_song_b.wav, doc: "the singing voice (WAV/FLAC/OGG/MP3)"}
  score: {default: out/singing/demo/song_b.mid, doc: "the song's MIDI score"}
  model: {default: out/singing/model_aiko.npz, doc: "a model written by face.save_model"}
  usd:   {default: singing/aiko_song_b.usda, doc: "stage to write (under the output folder)"}
nodes:
  voice:   {type: audio.load, params: {path: "${voice}"}}
  score:   {type: audio.read_midi, params: {path: "${score}"}}
  model:   {type: face.load_model, params: {path: "${model}"}}
  features: {type: face.singing_features, inputs: {model: model.model, audio: voice.audio, song: score.song}}
  lstm:    {type: face.lstm_predict, inputs: {model: model.model, features: features.features}}
  decode:  {type: face.nmf_decode, inputs: {model: model.model, activations: lstm.activations, mouth: features.mouth}}
  rig:     {type: face.demo_rig}
  write:   {type: face.write_animation, inputs: {animation: decode.animation, rig: rig.rig, song: score.song},
            params: {path: "${usd}"}}
  check:   {type: usd.validate, inputs: {stage: write.stage}}
outputs:
  stage: write.stage
  report: check.report
