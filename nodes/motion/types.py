"""Port types of the motion domain: a dance library with its analysis, and its transition table."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kagura.runner import port_type

__all__ = ["MotionLibrary", "TransitionTable"]


@port_type
@dataclass(eq=False)
class MotionLibrary:
    """Dances on one skeleton and frame rate, each with its music and its analysis (seed 5.4.1).

    clips : list[MotionClip], all on ``clips[0]``'s skeleton, at ``meta["fps"]``
    bpm : list[float], per clip
    beat_times, downbeat_times : list[np.ndarray [shape=(B_c,)]], seconds in each clip
    weight_effort : list[np.ndarray [shape=(T_c,)]], rad/s summed over joints
    motion_beats : list[np.ndarray [shape=(M_c,), int64]], frames
    beat_goodness : list[np.ndarray [shape=(B_c,)]], the E_beat curve g at each music beat
    meta : fps, height (rest-pose height), smooth_s, beat_source per clip, sigma_beats
    """

    name: str
    clips: list
    bpm: list
    beat_times: list
    downbeat_times: list
    weight_effort: list
    motion_beats: list
    beat_goodness: list
    meta: dict = field(default_factory=dict)


@port_type
@dataclass(eq=False)
class TransitionTable:
    """E_pose between every pair of beats of a library's clips (eq. 5.1's precomputed term).

    clip_names : list[str]
    offsets : np.ndarray [shape=(C + 1,), int64]; clip c's beats are rows offsets[c]:offsets[c+1]
    pose_distance : np.ndarray [shape=(N, N), float32], aligned RMS joint distance (skeleton units)
    pose_scale : float, the distance that maps to E_pose = 1
    beat_goodness, beat_times : np.ndarray [shape=(N,)], concatenated over clips
    meta : window_s, samples, percentile, stance_weight, contact_height
    stance : np.ndarray [shape=(N,), int8] or None, the foot each beat's pose stands on (0/1, -1: none
        or both; None: tables made before the stance term)
    """

    clip_names: list
    offsets: np.ndarray
    pose_distance: np.ndarray
    pose_scale: float
    beat_goodness: np.ndarray
    beat_times: np.ndarray
    meta: dict = field(default_factory=dict)
    stance: np.ndarray | None = None

    def block(self, a: int, b: int) -> np.ndarray:
        """E_pose distances [shape=(Na, Nb)] from clip ``a``'s beats to clip ``b``'s."""
        o = self.offsets
        return self.pose_distance[o[a]:o[a + 1], o[b]:o[b + 1]]
