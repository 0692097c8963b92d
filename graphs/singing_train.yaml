kagura: 1
name: singing_train
description: >
  Singing face (seed ch. 4) on the synthetic singer data set: make the takes, export them as
  WAV / MIDI / Live Link Face files, train one singer's model on one song, save it (and its
  causal twin for graphs/singing_live.yaml, model_<singer>_live.npz), and run
  Table 4.1 (ablation, NMF, mean pose), the individuality check and the tempo test.
params:
  seed: {default: 0, doc: "seed of the data set and of training"}
  fps: {default: 30.0, doc: "capture frame rate"}
  singer: {default: aiko, doc: "singer whose model is saved (aiko, bao or chiara)"}
  epochs: {default: 30, doc: "training epochs per model (the seed's 200 take ~40 s per model here; 30 keeps make demo at a few minutes)"}
  threads: {default: auto, doc: "torch CPU threads (auto: half the CPUs, 1 to 4)"}
  eval_seeds: {default: [0], doc: "training seeds Table 4.1 averages over (docs/singing_face.md uses [0, 1, 2])"}
nodes:
  data:    {type: face.demo_singers, params: {seed: "${seed}", fps: "${fps}"}}
  export:  {type: face.export_dataset, inputs: {dataset: data.dataset}, params: {path: singing/demo/manifest.json}}
  takes:   {type: face.select_takes, inputs: {dataset: data.dataset}, params: {singers: ["${singer}"], songs: [song_a]}}
  mouth:   {type: face.select_takes, inputs: {dataset: data.dataset}, params: {singers: [], songs: [song_a]}}
  train:   {type: face.train_singing, inputs: {takes: takes.takes, mouth_takes: mouth.takes},
            params: {epochs: "${epochs}", seed: "${seed}", threads: "${threads}"}}
  save:    {type: face.save_model, inputs: {model: train.model}, params: {path: "singing/model_${singer}.npz"}}
  # the live graph's model: trained the same way, causal (no look-ahead: 21 ms instead of 155 ms)
  train_live: {type: face.train_singing, inputs: {takes: takes.takes, mouth_takes: mouth.takes},
            params: {epochs: "${epochs}", seed: "${seed}", threads: "${threads}", look_ahead_s: 0.0}}
  save_live: {type: face.save_model, inputs: {model: train_live.model}, params: {path: "singing/model_${singer}_live.npz"}}
  eval:    {type: face.evaluate_singing, inputs: {dataset: data.dataset},
            params: {epochs: "${epochs}", seeds: "${eval_seeds}", threads: "${threads}", figure: singing/curves.png}}
  table:   {type: core.write_table, inputs: {table: eval.table}, params: {path: singing/table_4_1.json}}
  indiv:   {type: core.write_table, inputs: {table: eval.individuality}, params: {path: singing/individuality.json}}
  tempo:   {type: core.write_table, inputs: {table: eval.tempo}, params: {path: singing/tempo.json}}
outputs:
  model: save.file
  live_model: save_live.file
  table: table.file
  figure: eval.figure
