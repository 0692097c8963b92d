"""Writing a performer shot: 3 minutes at 60 fps, a 100-joint skeleton, a 52-blendshape face.

The four layers (rig, face_anim, body_anim, shot) through kagura.nodes.shot.performer.write_shot,
once as .usdc and once as .usda; the time of each write and the files' sizes side by side.
The target is under 10 s for the shot.

    .venv/bin/python tests/benchmarks/bench_shot.py [--json out/bench/bench_shot.json] [--seconds 180]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf

from kagura.nodes.core import quat
from kagura.nodes.face.usdface import demo_face_rig
from kagura.nodes.shot.body import demo_body
from kagura.nodes.shot.performer import shot_frames, write_shot
from kagura.nodes.shot.types import Character


def skeleton(n_joints: int = 100):
    """A humanoid-like tree of `n_joints`: a spine of 10 with 4 limbs and the rest as fingers."""
    names, parents, offsets = ["Hips"], [-1], [[0.0, 95.0, 0.0]]
    spine = 0
    for k in range(9):
        names.append("Head" if k == 8 else f"Spine{k}")
        parents.append(spine)
        offsets.append([0.0, 7.0, 0.0])
        spine = len(names) - 1
    rng = np.random.default_rng(0)
    while len(names) < n_joints:
        j = int(rng.integers(0, len(names)))
        if names[j] == "Head":
            continue
        names.append(f"J{len(names)}")
        parents.append(j)
        offsets.append(list(rng.normal(0, 6, 3)))
    return names, np.array(parents), np.array(offsets)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=180.0)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--joints", type=int, default=100)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures as one flat JSON object")
    args = ap.parse_args()

    names, parents, offsets = skeleton(args.joints)
    J = len(names)
    rest_q = np.tile([1.0, 0, 0, 0], (J, 1))
    character = Character(name="bench", joint_names=names, parents=parents, rest_translations=offsets,
                          rest_rotations=rest_q, head="Head", **demo_body(names, parents, offsets, rest_q))
    r = demo_face_rig()
    face = {"points": r["points"], "face_counts": r["face_counts"], "face_indices": r["face_indices"],
            "names": r["names"], "offsets": r["offsets"], "pivot": r["neck"]}
    n = shot_frames(args.seconds, args.fps)
    rng = np.random.default_rng(1)
    t = np.arange(n) / args.fps
    axes = rng.normal(size=(J, 3))
    rot = quat.from_rotvec(0.3 * np.sin(2 * np.pi * 0.5 * t)[:, None, None] * axes[None] / np.linalg.norm(axes, axis=1)[None, :, None])
    root = np.c_[np.zeros(n), 95 + 3 * np.sin(2 * np.pi * t), np.zeros(n)]
    weights = rng.uniform(0, 1, (n, 52))
    head = np.c_[20 * np.sin(t), 10 * np.sin(1.3 * t), 5 * np.sin(0.7 * t)]
    figures = {"seconds": args.seconds, "fps": args.fps, "frames": n, "joints": J, "blendshapes": 52,
               "body_vertices": len(character.points), "face_vertices": len(r["points"])}
    with tempfile.TemporaryDirectory() as tmp:
        song = Path(tmp) / "song.wav"
        sf.write(song, np.zeros(int(args.seconds * 8000), dtype=np.float32), 8000)
        for ext in (".usdc", ".usda"):
            folder = Path(tmp) / ext[1:]
            t0 = time.perf_counter()
            paths = write_shot(folder, character=character, face=face, face_weights=weights, head_angles=head,
                               root_translation=root, rotations=rot, fps=args.fps, song_file=song,
                               music={"bpm": 120.0, "beat_times": list(np.arange(0.5, args.seconds, 0.5))},
                               ext=ext)
            figures[f"write_{ext[1:]}_s"] = round(time.perf_counter() - t0, 3)
            for k in ("rig", "face", "body", "shot"):
                figures[f"{k}_{ext[1:]}_mb"] = round(paths[k].stat().st_size / 1e6, 3)
            figures[f"total_{ext[1:]}_mb"] = round(sum(paths[k].stat().st_size for k in ("rig", "face", "body", "shot")) / 1e6, 3)
    print(f"{args.seconds:g} s at {args.fps:g} fps = {n} frames, {J} joints, 52 blendshapes, "
          f"{figures['body_vertices']} body + {figures['face_vertices']} face vertices")
    print(f"{'layer':<8}{'usdc MB':>10}{'usda MB':>10}")
    for k in ("rig", "face", "body", "shot", "total"):
        print(f"{k:<8}{figures[f'{k}_usdc_mb']:>10.3f}{figures[f'{k}_usda_mb']:>10.3f}")
    print(f"write time: usdc {figures['write_usdc_s']:.2f} s, usda {figures['write_usda_s']:.2f} s (target < 10 s)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
