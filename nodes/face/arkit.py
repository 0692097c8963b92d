"""Apple ARKit's 52 face blendshape names, and the mouth / non-mouth split of seed chapter 4.

This is the one place kagura spells the ARKit names; the Character Transfer and live-mode
code import them from here.

The seed (section 4.3) predicts the non-mouth parameters of a 51-shape rig (19 shapes) and
takes the mouth from VisemeNet. With ARKit's names the non-mouth set is the eye, brow, cheek
and nose shapes (24 of 52, NOTES.md section 2); the mouth set is every ``jaw*``, ``mouth*``
shape and ``tongueOut`` (28). ``cheekPuff`` counts as non-mouth, as in NOTES.md.
"""
from __future__ import annotations

__all__ = [
    "ARKIT_52", "MOUTH_PREFIXES", "HEAD_CHANNELS", "EYE_CHANNELS",
    "split_mouth", "canonical_name", "match_names",
]

#: the 52 ARKit blendshape location names, in Apple's ARFaceAnchor.BlendShapeLocation order
ARKIT_52 = [
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
]

#: a blendshape whose name starts with one of these (case-insensitive) is a mouth shape
MOUTH_PREFIXES = ("jaw", "mouth", "tongue")

#: head rotation channels of a capture (degrees in kagura; Live Link Face writes radians)
HEAD_CHANNELS = ["headYaw", "headPitch", "headRoll"]
#: eye rotation channels of a Live Link Face capture (kept, not predicted)
EYE_CHANNELS = ["leftEyeYaw", "leftEyePitch", "leftEyeRoll",
                "rightEyeYaw", "rightEyePitch", "rightEyeRoll"]

_CANON = {n.lower(): n for n in ARKIT_52 + HEAD_CHANNELS + EYE_CHANNELS}


def canonical_name(name: str) -> str | None:
    """ARKit spelling of a channel name written in any case (``EyeBlinkLeft`` -> ``eyeBlinkLeft``).

    Returns None for a name that is not an ARKit blendshape, head or eye channel.
    """
    return _CANON.get(name.strip().replace("_", "").lower())


def match_names(names) -> dict[str, int]:
    """Map the ARKit channels found in `names` (any case) to their index in `names`."""
    found = {}
    for i, n in enumerate(names):
        c = canonical_name(n)
        if c is not None and c not in found:
            found[c] = i
    return found


def split_mouth(names, mouth_prefixes=MOUTH_PREFIXES) -> tuple[list[str], list[str]]:
    """Split blendshape names into (mouth, non_mouth) lists, order kept.

    Parameters
    ----------
    names : list of str
        blendshape names (ARKit or any rig's own).
    mouth_prefixes : sequence of str
        a name starting with one of these, ignoring case, is a mouth shape.

    Examples
    --------
    >>> mouth, rest = split_mouth(ARKIT_52)
    >>> len(mouth), len(rest)
    (28, 24)
    """
    prefixes = tuple(p.lower() for p in mouth_prefixes)
    mouth = [n for n in names if n.lower().startswith(prefixes)]
    rest = [n for n in names if not n.lower().startswith(prefixes)]
    return mouth, rest
