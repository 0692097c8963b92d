kagura: 1
name: dance_mix
description: >
  DanceDJ (seed ch. 5) offline: six procedural dances and their drum tracks, beat tracking of
  the music, the library analysis (Weight Effort, motion beats, E_beat), the pairwise E_pose
  transition table, an offline DJ set mixed to a 120 BPM drum track (two decks, SYNC, CUE on
  the best E_trans beat, crossfades), written as a validated UsdSkel stage and a BVH, plus
  the evaluation table and the figures of seed figs. 5.3-5.5.
params:
  seed: {default: 0, doc: "seed of the demo dances"}
  bpm: {default: 120.0, doc: "tempo of the set's music (the master clock)"}
  trials: {default: 200, doc: "transitions per method in the evaluation"}
nodes:
  dances:  {type: motion.demo_dances, params: {seed: "${seed}"}}
  beats:   {type: motion.beat_track, inputs: {audio: dances.audio}}
  library: {type: motion.library, inputs: {clips: dances.clips, songs: beats.songs}, params: {name: demo}}
  table:   {type: motion.transition_table, inputs: {library: library.library}}
  music:   {type: motion.demo_music, params: {bpm: "${bpm}", n_beats: 100, path: dance_mix/music.wav}}
  grid:    {type: audio.song_from_audio, inputs: {audio: music.audio}}
  set:
    type: motion.offline_set
    inputs: {library: library.library, table: table.table, song: grid.song}
    params:
      name: demo_set
      actions:
        - {beat: 0, do: load, deck: A, clip: bounce}
        - {beat: 0, do: play, deck: A}
        - {beat: 0, do: sync, deck: A}
        - {beat: 12, do: load, deck: B, clip: wave}
        - {beat: 16, do: cue, deck: B, target: best}
        - {beat: 16, do: play, deck: B}
        - {beat: 16, do: sync, deck: B}
        - {beat: 16, do: crossfader, value: 1.0, over_beats: 2}
        - {beat: 28, do: load, deck: A, clip: robot}
        - {beat: 32, do: cue, deck: A, target: best}
        - {beat: 32, do: play, deck: A}
        - {beat: 32, do: sync, deck: A}
        - {beat: 32, do: crossfader, value: 0.0, over_beats: 2}
        - {beat: 40, do: scrub, deck: A, value: 3}
        - {beat: 44, do: load, deck: B, clip: step_touch}
        - {beat: 48, do: cue, deck: B, target: best}
        - {beat: 48, do: play, deck: B}
        - {beat: 48, do: sync, deck: B}
        - {beat: 48, do: crossfader, value: 0.5, over_beats: 4}
        - {beat: 60, do: crossfader, value: 1.0, over_beats: 2}
        - {beat: 64, do: load, deck: A, clip: clap}
        - {beat: 68, do: cue, deck: A, target: best}
        - {beat: 68, do: play, deck: A}
        - {beat: 68, do: speed, deck: A, value: 1.0}
        - {beat: 68, do: sync, deck: A}
        - {beat: 68, do: crossfader, value: 0.0, over_beats: 1}
  usd:     {type: motion.write_usd, inputs: {clip: set.clip, song: grid.song}, params: {path: dance_mix/demo_set.usda}}
  check:   {type: usd.validate, inputs: {stage: usd.stage}}
  bvh:     {type: motion.write_bvh, inputs: {clip: set.clip}, params: {path: dance_mix/demo_set.bvh}}
  eval:    {type: motion.evaluate, inputs: {library: library.library, table: table.table},
            params: {n_trials: "${trials}", seed: "${seed}", figures: dance_mix/figures, report: dance_mix/evaluation.json}}
  results: {type: core.write_table, inputs: {table: eval.table}, params: {path: dance_mix/transition_quality.json}}
outputs:
  stage: usd.stage
  bvh: bvh.file
  report: eval.report
