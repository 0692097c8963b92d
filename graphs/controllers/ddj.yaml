kagura_mapping: 1
name: ddj
doc: >
  A two-deck DJ controller (Pioneer DDJ-style numbering: deck A on MIDI channel 1, deck B on
  channel 2, the mixer on channel 7, the pads of deck A/B on channels 8/10; mido counts
  channels from 0, so they are 0, 1, 6, 7, 9 below). The seed's table 5.1: tempo fader ->
  speed, crossfader -> mix, pinch fader -> the E_trans weights, jog wheel -> scrub, PLAY,
  SYNC, CUE (best transition). The pads load the library's dances (pad k -> clip k). Check the
  numbers of your own unit with `python -m kagura.nodes.live.learn` (they differ between models).
controls:
  # mixer section
  - {cc: 31, channel: 6, action: crossfader}                              # crossfader: left = deck A, right = deck B
  - {cc: 23, channel: 6, action: weights}                                 # pinch fader: left = beat sync (w1), right = pose (w2)
  - {cc: 13, channel: 6, action: master_bpm, range: [60, 180]}            # master tempo knob (no Link: the DJ's BPM by hand)
  # deck A (channel 0)
  - {cc: 0, channel: 0, action: speed, deck: A, range: [0.92, 1.08]}      # tempo fader, +-8 %
  - {cc: 33, channel: 0, action: scrub, deck: A, relative: offset64}      # jog wheel: 1 tick = 1 frame
  - {note: 11, channel: 0, action: toggle, deck: A}                       # PLAY/PAUSE
  - {note: 12, channel: 0, action: cue, deck: A, target: best}            # CUE: jump to the best E_trans beat
  - {note: 88, channel: 0, action: sync, deck: A, toggle: true}           # SYNC on/off
  # deck B (channel 1)
  - {cc: 0, channel: 1, action: speed, deck: B, range: [0.92, 1.08]}
  - {cc: 33, channel: 1, action: scrub, deck: B, relative: offset64}
  - {note: 11, channel: 1, action: toggle, deck: B}
  - {note: 12, channel: 1, action: cue, deck: B, target: best}
  - {note: 88, channel: 1, action: sync, deck: B, toggle: true}
  # performance pads, deck A (channel 7) and deck B (channel 9): pad k loads library clip k
  - {note: 0, channel: 7, action: load, deck: A, clip: 0}
  - {note: 1, channel: 7, action: load, deck: A, clip: 1}
  - {note: 2, channel: 7, action: load, deck: A, clip: 2}
  - {note: 3, channel: 7, action: load, deck: A, clip: 3}
  - {note: 4, channel: 7, action: load, deck: A, clip: 4}
  - {note: 5, channel: 7, action: load, deck: A, clip: 5}
  - {note: 0, channel: 9, action: load, deck: B, clip: 0}
  - {note: 1, channel: 9, action: load, deck: B, clip: 1}
  - {note: 2, channel: 9, action: load, deck: B, clip: 2}
  - {note: 3, channel: 9, action: load, deck: B, clip: 3}
  - {note: 4, channel: 9, action: load, deck: B, clip: 4}
  - {note: 5, channel: 9, action: load, deck: B, clip: 5}
