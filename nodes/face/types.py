"""Port types of the face domain: singing takes and the demo singer data set."""
from __future__ import annotations

from dataclasses import dataclass, field

from kagura.runner import port_type

from ..audio import types as _audio_types  # noqa: F401  (registers SongInfo, a field of SingingTake)
from . import singing as _singing

__all__ = ["SingingTake", "SingerDataset"]

#: voice + capture + song of one performance (:class:`kagura.nodes.face.singing.SingingTake`)
SingingTake = port_type(_singing.SingingTake)


@port_type
@dataclass(eq=False)
class SingerDataset:
    """Takes of several singers and songs: ``takes[i]`` is singer ``takes[i].singer`` singing
    ``takes[i].meta["song"]``."""

    takes: list
    meta: dict = field(default_factory=dict)

    def get(self, singer: str, song: str):
        for t in self.takes:
            if t.singer == singer and t.meta.get("song") == song:
                return t
        raise KeyError(f"no take of {singer!r} singing {song!r}; takes: {[t.name for t in self.takes]}")
