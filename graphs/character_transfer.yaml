kagura: 1
name: character_transfer
description: >-
  Character Transfer (seed ch. 3) on generated demo assets: a human source rig, a character of a
  different topology and four artist examples; DT, then CT in its stages (segment -> blend_map ->
  solve_transfer) with automatic and hand-made regions and the linear-blending baseline; Tables
  3.1/3.2, inverted triangles, figures, the rig as UsdSkel, and what to sculpt next.
params:
  seed: {default: 0, doc: "seed of the demo target's triangulation"}
  training: {default: [jawOpen, mouthSmileLeft, eyeBlinkLeft, mouthFunnel], doc: "artist examples to learn from"}
  depth: {default: 4, doc: "region tree depth (2**depth leaves)"}
  suggestions: {default: 4, doc: "how many next examples to suggest"}
  random_orders: {default: 4, doc: "random orders the suggestion is checked against"}
nodes:
  assets:  {type: mesh.demo_assets, params: {seed: "${seed}"}}
  corr:    {type: mesh.correspondence,
            inputs: {source: assets.source, target: assets.target, markers: assets.markers}}
  # Character Transfer in its stages (mesh.character_transfer is the same in one node):
  # DT once, the automatic segmentation, the blended individuality mappings, the global solve
  dt:      {type: mesh.deformation_transfer,
            inputs: {rig: assets.source, target: assets.target, correspondence: corr.correspondence}}
  segment: {type: mesh.segment, inputs: {target: assets.target, examples: assets.artist},
            params: {training: "${training}", depth: "${depth}"}}
  blend:   {type: mesh.blend_map, inputs: {dt: dt.rig, examples: assets.artist, regions: segment.regions},
            params: {training: "${training}"}}
  ct:      {type: mesh.solve_transfer, inputs: {dt: dt.rig, mappings: blend.mappings}}
  # hand-made regions swapped in for the automatic ones
  blend_hand: {type: mesh.blend_map, inputs: {dt: dt.rig, examples: assets.artist, regions: assets.hand_regions},
               params: {training: "${training}"}}
  ct_hand: {type: mesh.solve_transfer, inputs: {dt: dt.rig, mappings: blend_hand.mappings}}
  # the linear-blending baseline (fig. 3.5) on the automatic regions
  blend_linear: {type: mesh.blend_map, inputs: {dt: dt.rig, examples: assets.artist, regions: segment.regions},
                 params: {training: "${training}", blend: linear}}
  ct_linear: {type: mesh.solve_transfer, inputs: {dt: dt.rig, mappings: blend_linear.mappings}}
  evaluate: {type: mesh.evaluate,
             inputs: {truth: assets.artist, dt: dt.rig, ct: ct.rig, ct_hand: ct_hand.rig, ct_linear: ct_linear.rig}}
  table_3_1: {type: core.write_table, inputs: {table: evaluate.table_3_1}, params: {path: character_transfer/table_3_1.json}}
  table_3_2: {type: core.write_table, inputs: {table: evaluate.table_3_2}, params: {path: character_transfer/table_3_2.json}}
  inversions: {type: core.write_table, inputs: {table: evaluate.inversions}, params: {path: character_transfer/inversions.json}}
  blending: {type: mesh.blending_study, inputs: {dt: dt.rig, examples: assets.artist, regions: segment.regions},
             params: {training: "${training}", seed: "${seed}", figure: character_transfer/fig3_5_blending.png}}
  blending_table: {type: core.write_table, inputs: {table: blending.table}, params: {path: character_transfer/blending.json}}
  figures: {type: mesh.figures,
            inputs: {truth: assets.artist, dt: dt.rig, ct: ct.rig, regions: segment.regions, ct_hand: ct_hand.rig,
                     hand_regions: assets.hand_regions},
            params: {expression: mouthPucker, error_maps: character_transfer/fig3_7_error_maps.png,
                     regions_figure: character_transfer/fig3_4_regions.png}}
  suggest: {type: mesh.suggest_next, inputs: {dt: dt.rig, regions: segment.regions, truth: assets.artist},
            params: {training: "${training}", count: "${suggestions}", n_random: "${random_orders}",
                     figure: character_transfer/suggest_next.png}}
  suggest_ranking: {type: core.write_table, inputs: {table: suggest.ranking}, params: {path: character_transfer/suggest_ranking.json}}
  suggest_check: {type: core.write_table, inputs: {table: suggest.check}, params: {path: character_transfer/suggest_check.json}}
  write:   {type: usd.write_rig, inputs: {rig: ct.rig, regions: segment.regions},
            params: {path: character_transfer/character_rig.usda, preview: true}}
  write_dt: {type: usd.write_rig, inputs: {rig: dt.rig, regions: segment.regions},
            params: {path: character_transfer/character_rig_dt.usda, preview: false}}
  # the CT rig for sculpting tools: one OBJ per shape
  write_obj: {type: mesh.write_obj, inputs: {rig: ct.rig}, params: {folder: character_transfer/character_rig_obj}}
  validate: {type: usd.validate, inputs: {stage: write.stage}}
outputs:
  rig: write.stage
  table_3_1: table_3_1.file
  table_3_2: table_3_2.file
