"""kagura's node library: one subpackage per domain, in layers that depend one way.

Each domain keeps its algorithms in plain modules and its node declarations in `nodes.py`,
registered through the ``kagura.nodes`` entry-point group (pyproject.toml). A module may import
the engine (``kagura.runner``), its own domain, and domains of lower layers only; never a domain
of its own layer or above (``tests/test_layers.py`` reads every import and holds this).
"""

#: layer of every domain: 0 depends on the engine alone, and each layer on the ones below
LAYERS = {
    "core": 0,                           # quaternions, shared port types, array helpers
    "usd": 1, "audio": 1,                # stage helpers and the one UsdSkel writer; audio features, songs
    "mesh": 2, "motion": 2,              # Character Transfer; dance analysis and the mixer
    "face": 3, "live": 3, "view": 3,     # singing face; live controller and MIDI; browser view
    "shot": 4,                           # one performer: body, face and song composed as a USD shot
}
