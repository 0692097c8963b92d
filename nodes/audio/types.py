"""Port types of the audio domain: decoded audio and song information."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kagura.runner import port_type

from . import song as _song

__all__ = ["Audio", "SongInfo"]


@port_type
@dataclass(eq=False)
class Audio:
    """Decoded mono audio.

    samples : np.ndarray [shape=(n,), float32] at `sr` Hz
    meta : what :func:`kagura.nodes.audio.io.load_audio` measured (duration, peak, clipping, source)
    """

    samples: np.ndarray
    sr: int
    name: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return len(self.samples) / self.sr


#: melody notes and beat grid (:class:`kagura.nodes.audio.song.SongInfo`), as a port type
SongInfo = port_type(_song.SongInfo)
