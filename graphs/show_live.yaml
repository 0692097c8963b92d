kagura: 1
name: show_live
description: >
  The whole live show (seed chs. 4 and 5 together): graphs/dance_live.yaml's DanceDJ (MIDI in ->
  controller -> two-deck mixer -> recorder, the browser screen) plus the singer's microphone at
  the performer page: press MIC there (or open it with ?mic=1), the page streams the voice up its
  WebSocket (view.microphone), the causal singing model turns it into face frames
  (face.live_predict, 21 ms behind the voice), the pages draw the face next to the dancer and the
  performance is recorded as a second validated stage. The song information the face model reads
  is the set's music (its beat grid and melody). Open http://127.0.0.1:8765/ in a browser on this
  machine (microphones need a secure context: 127.0.0.1 or localhost). `make demo` writes the
  model (out/singing/model_aiko_live.npz); train your own with graphs/singing_train_capture.yaml.
params:
  seed: {default: 0, doc: "seed of the demo dances"}
  bpm: {default: 120.0, doc: "tempo of the set's music (the master clock)"}
  midi: {default: "", doc: "MIDI source: socket:HOST:PORT, port:NAME, file:PATH.mid; empty: the demo performance"}
  mapping: {default: "${graph_dir}/controllers/ddj.yaml", doc: "controller mapping YAML"}
  view_port: {default: 8765, doc: "port of the browser screen on 127.0.0.1 (0: any free port)"}
  osc: {default: "", doc: "OSC out (VMC protocol, docs/live.md) to HOST:PORT, e.g. 127.0.0.1:39539; empty: off"}
  model: {default: out/singing/model_aiko_live.npz, doc: "singing model (face.save_model): the causal one a train graph writes"}
  mic_record: {default: show_live/voice.wav, doc: "the voice as the loop received it (under the output folder)"}
nodes:
  # ---- batch part (as graphs/dance_mix.yaml): computed once, cached
  dances:  {type: motion.demo_dances, params: {seed: "${seed}"}}
  beats:   {type: motion.beat_track, inputs: {audio: dances.audio}}
  library: {type: motion.library, inputs: {clips: dances.clips, songs: beats.songs}, params: {name: demo}}
  table:   {type: motion.transition_table, inputs: {library: library.library}}
  music:   {type: motion.demo_music, params: {bpm: "${bpm}", n_beats: 100, path: show_live/music.wav}}
  grid:    {type: audio.song_from_audio, inputs: {audio: music.audio}}
  perf:    {type: live.demo_performance, params: {mapping: "${mapping}", bpm: "${bpm}", path: show_live/demo_performance.mid}}
  # ---- live part: ticked every frame
  midi:    {type: live.midi_in, inputs: {file: perf.file}, params: {source: "${midi}"}}
  control: {type: live.controller, params: {mapping: "${mapping}", source: midi}}
  # the DJ's MIDI clock (if the source sends one) drives the master tempo and beat
  clock:   {type: live.midi_clock, inputs: {actions: control.actions}, params: {source: midi}}
  mixer:
    type: motion.live_mixer
    inputs: {library: library.library, table: table.table, song: grid.song, actions: clock.actions}
    params: {decks: {A: bounce}}
  record:
    type: motion.record_live
    inputs: {frame: mixer.frame, library: library.library, song: grid.song}
    params: {path: show_live/live_set.usda, set_path: show_live/live_set.yaml}
  # the performer's screen and the audience view in a browser (docs/live_view.md)
  # the 3D stage draws a skinned glTF instead of the mannequin with, e.g.,
  # params: {port: "${view_port}", character: ../shared/data/character/CesiumMan.glb}
  # ---- the singer: the performer page's microphone -> the face, on the pages and recorded
  model:   {type: face.load_model, params: {path: "${model}"}}
  rig:     {type: face.demo_rig}
  mic:     {type: view.microphone, params: {port: "${view_port}", record: "${mic_record}"}}
  face:    {type: face.live_predict, inputs: {model: model.model, block: mic.block, song: grid.song}}
  face_rec: {type: face.record_live, inputs: {frame: face.frame, rig: rig.rig, song: grid.song},
            params: {path: show_live/face.usda}}
  view:    {type: view.dance, inputs: {frame: mixer.frame, face: face.frame, rig: rig.rig}, params: {port: "${view_port}"}}
  # pose, decks, beat and bpm to VTuber tools and engines over OSC (off unless --set osc=HOST:PORT)
  osc:     {type: live.osc_out, inputs: {frame: mixer.frame, clock: clock.clock}, params: {to: "${osc}"}}
  # ---- after the loop
  check:   {type: usd.validate, inputs: {stage: record.stage}}
  check_face: {type: usd.validate, inputs: {stage: face_rec.stage}}
outputs:
  stage: record.stage
  face_stage: face_rec.stage
  report: check.report
  face_report: check_face.report
