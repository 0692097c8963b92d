kagura: 1
name: dance_mix_real
description: >
  DanceDJ (seed ch. 5) on real motion capture: three CMU subject-5 dances and two Bandai Namco
  clips (retargeted onto the CMU skeleton by their profiles), mixed to a real song (Kevin
  MacLeod's "Vibe Ace", CC-BY) whose beat grid kagura tracks. Motion beats are used where the
  clip's own periodicity is trusted, else the clip plays free (cue points every 0.5 s): the
  evaluation table says which. Written as a validated UsdSkel stage and a BVH. Needs the
  project's shared data (`--set data=DIR`, default ../shared/data beside the repository);
  `make demo` runs it when that folder is there and says so when it is not.
params:
  data: {default: "${graph_dir}/../../shared/data", doc: "the shared data folder (bvh/ and audio/ inside)"}
  trials: {default: 200, doc: "transitions per method in the evaluation (make demo uses 100)"}
nodes:
  cmu_02:  {type: motion.read_bvh, params: {path: "${data}/bvh/cmu_005_02.bvh", name: cmu_02}}
  cmu_05:  {type: motion.read_bvh, params: {path: "${data}/bvh/cmu_005_05.bvh", name: cmu_05}}
  cmu_09:  {type: motion.read_bvh, params: {path: "${data}/bvh/cmu_005_09.bvh", name: cmu_09}}
  walk:    {type: motion.read_bvh, params: {path: "${data}/bvh/bandai/dataset-1_walk_musical_001.bvh", name: walk}}
  kick:    {type: motion.read_bvh, params: {path: "${data}/bvh/bandai/dataset-1_kick_normal_001.bvh", name: kick}}
  library:
    type: motion.library
    inputs: {clips: [cmu_02.clip, cmu_05.clip, cmu_09.clip, walk.clip, kick.clip]}
    params: {name: real, smooth_s: 0.04}
  table:   {type: motion.transition_table, inputs: {library: library.library}}
  music:   {type: audio.load, params: {path: "${data}/audio/Kevin_MacLeod_-_Vibe_Ace.ogg"}}
  grid:    {type: audio.song_from_audio, inputs: {audio: music.audio}}
  set:
    type: motion.offline_set
    inputs: {library: library.library, table: table.table, song: grid.song}
    params:
      name: real_set
      duration: 40.0
      actions:
        - {beat: 0, do: load, deck: A, clip: cmu_02}
        - {beat: 0, do: play, deck: A}
        - {beat: 12, do: load, deck: B, clip: walk}
        - {beat: 16, do: cue, deck: B, target: best}
        - {beat: 16, do: play, deck: B}
        - {beat: 16, do: crossfader, value: 1.0, over_beats: 2}
        - {beat: 28, do: load, deck: A, clip: cmu_05}
        - {beat: 32, do: cue, deck: A, target: best}
        - {beat: 32, do: play, deck: A}
        - {beat: 32, do: crossfader, value: 0.0, over_beats: 2}
        - {beat: 44, do: load, deck: B, clip: cmu_09}
        - {beat: 48, do: cue, deck: B, target: best}
        - {beat: 48, do: play, deck: B}
        - {beat: 48, do: crossfader, value: 1.0, over_beats: 2}
  usd:     {type: motion.write_usd, inputs: {clip: set.clip, song: grid.song}, params: {path: dance_mix_real/real_set.usda}}
  check:   {type: usd.validate, inputs: {stage: usd.stage}}
  bvh:     {type: motion.write_bvh, inputs: {clip: set.clip}, params: {path: dance_mix_real/real_set.bvh}}
  eval:    {type: motion.evaluate, inputs: {library: library.library, table: table.table},
            params: {n_trials: "${trials}", figures: dance_mix_real/figures, report: dance_mix_real/evaluation.json}}
  results: {type: core.write_table, inputs: {table: eval.table}, params: {path: dance_mix_real/transition_quality.json}}
outputs:
  stage: usd.stage
  bvh: bvh.file
  report: eval.report
