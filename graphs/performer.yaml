kagura: 1
name: performer
description: >
  One performer (the seed's three systems together): the Character Transfer face rig on the
  head of a generated skinned body, singing a song with the trained singing-face model while
  dancing a DJ set mixed to the same song's beat grid. Written as a USD shot composed of layers
  (rig.usda, face_anim.usda, body_anim.usda, shot.usda with the song as a SpatialAudio prim),
  one fps and one song, each layer validated. Defaults use the files that graphs/singing_train.yaml
  and graphs/character_transfer.yaml write (make demo runs them first).
params:
  voice: {default: out/singing/demo/aiko_song_b.wav, doc: "the song the performer sings (WAV/FLAC/OGG/MP3)"}
  score: {default: out/singing/demo/song_b.mid, doc: "the song's MIDI score (beats and melody)"}
  model: {default: out/singing/model_aiko.npz, doc: "a singing model written by face.save_model"}
  face_rig: {default: out/character_transfer/character_rig.usda, doc: "the face rig (a UsdSkel blendshape rig)"}
  fps: {default: 30.0, doc: "the shot's frame rate"}
  head_weight: {default: 1.0, doc: "how much of the singing head rotation is added to the dance's head"}
  seed: {default: 0, doc: "seed of the demo dances"}
nodes:
  voice:   {type: audio.load, params: {path: "${voice}"}}
  score:   {type: audio.read_midi, params: {path: "${score}"}}
  model:   {type: face.load_model, params: {path: "${model}"}}
  face:    {type: face.predict_singing, inputs: {model: model.model, audio: voice.audio, song: score.song}}
  rig:     {type: usd.read_rig, params: {path: "${face_rig}"}}
  # the dance library of graphs/dance_mix.yaml (same nodes and parameters: cached after it)
  dances:  {type: motion.demo_dances, params: {seed: "${seed}"}}
  beats:   {type: motion.beat_track, inputs: {audio: dances.audio}}
  library: {type: motion.library, inputs: {clips: dances.clips, songs: beats.songs}, params: {name: demo}}
  table:   {type: motion.transition_table, inputs: {library: library.library}}
  set:
    type: motion.offline_set
    inputs: {library: library.library, table: table.table, song: score.song}
    params:
      name: performer_set
      fps: "${fps}"
      actions:
        - {beat: 0, do: load, deck: A, clip: bounce}
        - {beat: 0, do: play, deck: A}
        - {beat: 0, do: sync, deck: A}
        - {beat: 12, do: load, deck: B, clip: step_touch}
        - {beat: 16, do: cue, deck: B, target: best}
        - {beat: 16, do: play, deck: B}
        - {beat: 16, do: sync, deck: B}
        - {beat: 16, do: crossfader, value: 1.0, over_beats: 2}
        - {beat: 36, do: load, deck: A, clip: wave}
        - {beat: 40, do: cue, deck: A, target: best}
        - {beat: 40, do: play, deck: A}
        - {beat: 40, do: sync, deck: A}
        - {beat: 40, do: crossfader, value: 0.0, over_beats: 2}
        - {beat: 60, do: load, deck: B, clip: march}
        - {beat: 64, do: cue, deck: B, target: best}
        - {beat: 64, do: play, deck: B}
        - {beat: 64, do: sync, deck: B}
        - {beat: 64, do: crossfader, value: 1.0, over_beats: 2}
        - {beat: 84, do: load, deck: A, clip: clap}
        - {beat: 88, do: cue, deck: A, target: best}
        - {beat: 88, do: play, deck: A}
        - {beat: 88, do: sync, deck: A}
        - {beat: 88, do: crossfader, value: 0.0, over_beats: 2}
  body:    {type: shot.demo_body, inputs: {dance: set.clip}}
  shot:    {type: shot.write,
            inputs: {character: body.character, face_rig: rig.rig, face: face.animation, dance: set.clip,
                     audio: voice.audio, song: score.song},
            params: {folder: performer, fps: "${fps}", head_weight: "${head_weight}"}}
  check:        {type: usd.validate, inputs: {stage: shot.stage}}
  check_rig:    {type: usd.validate, inputs: {stage: shot.rig}}
  check_face:   {type: usd.validate, inputs: {stage: shot.face}}
  check_body:   {type: usd.validate, inputs: {stage: shot.body}}
outputs:
  shot: shot.stage
  report: shot.report
