"""DanceDJ (seed chapter 5): motion I/O, library analysis, transitions, the two-deck mixer.

Plain modules: :mod:`quat` (the project's quaternion math), :mod:`skeleton` (forward
kinematics, resampling, skeleton maps), :mod:`bvh`, :mod:`analysis` (Weight Effort, motion
beats, E_beat, E_pose, E_trans), :mod:`mixer` (decks and crossfader), :mod:`sets` (offline
sets), :mod:`demo` (procedural dances and music). Node declarations live in :mod:`nodes`.
"""
