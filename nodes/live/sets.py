"""DanceDJ set files with a recorded controller performance: MIDI to mixer actions.

A set file's ``midi: {file, mapping}`` names a MIDI recording of controller events and the
controller mapping that turns them into mixer actions, the same mapping `kagura live` applies
(:mod:`kagura.nodes.live.controller`). Reading the recording belongs here, in the live domain,
so that motion (below) never depends on MIDI; the YAML part of a set and its rendering are
motion's (:mod:`kagura.nodes.motion.sets`).
"""
from __future__ import annotations

from kagura.nodes.motion import sets as motion_sets

__all__ = ["midi_actions", "load_set"]


def midi_actions(midi_path, mapping) -> list[dict]:
    """Mixer actions from a recorded MIDI file of controller events.

    The mapping and the file are read by the live mode's own readers
    (:func:`kagura.nodes.live.controller.read_mapping`, :class:`kagura.nodes.live.midi.FileSource`),
    so a recorded performance turns into exactly the actions the live controller applied.

    Parameters
    ----------
    midi_path : str or Path
    mapping : Mapping or str or Path
        A :class:`kagura.nodes.live.controller.Mapping`, or the mapping file to read.

    Returns
    -------
    actions : list of dict
        ``{"at": seconds, "do": ..., ..., "line": mapping line, "source": mapping file}`` in
        time order; messages no control matches are skipped.
    """
    from .controller import Mapping, read_mapping
    from .midi import FileSource

    if not isinstance(mapping, Mapping):
        mapping = read_mapping(mapping)
    out = []
    for t, msg in FileSource(midi_path).messages:
        for a in mapping.actions(msg):
            src, _, line = str(a.pop("source", "")).rpartition(":")
            out.append({"at": float(t), **a, "line": int(line) if line.isdigit() else None, "source": src})
    return out


def load_set(path) -> dict:
    """Read a set file, its MIDI recording (if any) included; see :func:`kagura.nodes.motion.sets.load_set`."""
    return motion_sets.load_set(path, read_midi=midi_actions)
