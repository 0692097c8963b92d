kagura: 1
name: dance_live
description: >
  DanceDJ live (seed ch. 5, sections 5.3 and 5.5): the batch part of dance_mix.yaml (six demo
  dances, beat tracking, the library analysis, the E_pose transition table, the 120 BPM
  master grid), then live: MIDI in -> the controller mapping (graphs/controllers/ddj.yaml)
  -> the two-deck mixer -> a recorder that writes the show as a validated UsdSkel stage and
  a set file that motion.offline_set renders to the same poses. By default a scripted
  performance recorded as MIDI plays (`kagura live graphs/dance_live.yaml --fast` works on
  a fresh clone); a performer passes --set midi=socket:127.0.0.1:9080 (a controller bridge
  connects) or --set midi=port:NAME, and opens the screen at http://127.0.0.1:8765/
  (the audience view: /?audience=1). If that source sends MIDI clock (the DJ software's
  tempo and beat), live.midi_clock makes it the mixer's master clock. --set
  osc=127.0.0.1:39539 sends the show over OSC (VMC protocol) to VTuber tools and engines.
params:
  seed: {default: 0, doc: "seed of the demo dances"}
  bpm: {default: 120.0, doc: "tempo of the set's music (the master clock)"}
  midi: {default: "", doc: "MIDI source: socket:HOST:PORT, port:NAME, file:PATH.mid; empty: the demo performance"}
  mapping: {default: "${graph_dir}/controllers/ddj.yaml", doc: "controller mapping YAML"}
  view_port: {default: 8765, doc: "port of the browser screen on 127.0.0.1 (0: any free port)"}
  osc: {default: "", doc: "OSC out (VMC protocol, docs/live.md) to HOST:PORT, e.g. 127.0.0.1:39539; empty: off"}
nodes:
  # ---- batch part (as graphs/dance_mix.yaml): computed once, cached
  dances:  {type: motion.demo_dances, params: {seed: "${seed}"}}
  beats:   {type: motion.beat_track, inputs: {audio: dances.audio}}
  library: {type: motion.library, inputs: {clips: dances.clips, songs: beats.songs}, params: {name: demo}}
  table:   {type: motion.transition_table, inputs: {library: library.library}}
  music:   {type: motion.demo_music, params: {bpm: "${bpm}", n_beats: 100, path: dance_live/music.wav}}
  grid:    {type: audio.song_from_audio, inputs: {audio: music.audio}}
  perf:    {type: live.demo_performance, params: {mapping: "${mapping}", bpm: "${bpm}", path: dance_live/demo_performance.mid}}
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
    params: {path: dance_live/live_set.usda, set_path: dance_live/live_set.yaml}
  # the performer's screen and the audience view in a browser (docs/live_view.md)
  # the 3D stage draws a skinned glTF instead of the mannequin with, e.g.,
  # params: {port: "${view_port}", character: ../shared/data/character/CesiumMan.glb}
  view:    {type: view.dance, inputs: {frame: mixer.frame}, params: {port: "${view_port}"}}
  # pose, decks, beat and bpm to VTuber tools and engines over OSC (off unless --set osc=HOST:PORT)
  osc:     {type: live.osc_out, inputs: {frame: mixer.frame, clock: clock.clock}, params: {to: "${osc}"}}
  # ---- after the loop
  check:   {type: usd.validate, inputs: {stage: record.stage}}
outputs:
  stage: record.stage
  report: check.report
