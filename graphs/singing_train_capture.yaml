kagura: 1
name: singing_train_capture
description: >
  Singing face (seed ch. 4) for your own singer: train on voice recordings and their Live Link
  Face captures. Each take is a voice file with its capture of the same stem beside it
  (take1.wav + take1.csv or take1_livelinkface.csv); song information from take1.mid, else
  take1_notes.csv, else the voice itself. Give one folder or a list of files: several takes
  and songs of one singer train one model (model_<singer>.npz) and its causal twin for live
  use (model_<singer>_live.npz, no look-ahead). Then predict a new song from its audio with
  graphs/singing_predict_audio.yaml or live with graphs/singing_live_audio.yaml.
params:
  takes:   {default: [takes], doc: "voice files or folders of them (a capture of the same stem beside each voice)"}
  song:    {default: auto, doc: "song information: auto (MIDI, else notes CSV, else audio), midi, notes or audio"}
  singer:  {default: singer, doc: "singer name (in the model file name)"}
  epochs:  {default: 200, doc: "most training epochs (training stops on held-out error; recipe=seed runs all)"}
  recipe:  {default: held_out, doc: "held_out (early stopping on the end of each take) or seed (the seed's fixed epochs)"}
  seed:    {default: 0, doc: "training seed"}
  threads: {default: auto, doc: "torch CPU threads (auto: half the CPUs, 1 to 4)"}
nodes:
  takes:   {type: face.read_takes, params: {paths: "${takes}", song: "${song}", singer: "${singer}"}}
  train:   {type: face.train_singing, inputs: {takes: takes.takes},
            params: {epochs: "${epochs}", recipe: "${recipe}", seed: "${seed}", threads: "${threads}"}}
  save:    {type: face.save_model, inputs: {model: train.model}, params: {path: "singing/model_${singer}.npz"}}
  # the live graph's model: trained the same way, causal (no look-ahead: 21 ms instead of 155 ms)
  train_live: {type: face.train_singing, inputs: {takes: takes.takes},
            params: {epochs: "${epochs}", recipe: "${recipe}", seed: "${seed}", threads: "${threads}", look_ahead_s: 0.0}}
  save_live: {type: face.save_model, inputs: {model: train_live.model}, params: {path: "singing/model_${singer}_live.npz"}}
outputs:
  model: save.file
  live_model: save_live.file
