"""Benchmark: Deformation Transfer and Character Transfer per blendshape (seed: 13 s per
blendshape on a 5K-vertex face, i7-2600, one thread).

Measures on the demo assets (kagura.nodes.mesh.demo):
- 5K-vertex target: the one-time factorisation of A^T A, then DT and CT time per blendshape,
  against a baseline that builds and factorises the normal matrix again for every blendshape
  (what the seed's 13 s suggests), measured in the same run;
- a ~100K-vertex target with 52 blendshapes: correspondence, factorisation, DT of all 52,
  segmentation and CT of all 52, in all (wall clock, and CPU time of this process, which a
  loaded machine inflates less); peak resident memory;
- the real face (tests/support/real_face.py, ICT FaceKit from ../shared; skipped without it):
  factorisation, DT and CT per shape, and held-out RMSE ratios CT/DT with 4 and 8 examples and
  CT over the per-vertex 3x3 linear map baseline (fitted to the examples, ridge toward the
  identity, applied to the DT offsets), means over the individuality kinds and both target
  topologies; the worst held-out shape's CT/DT; the training examples' largest error
  (``--vertex agree|mean|only|none``: character_transfer's per-vertex maps averaged with CT and
  shrunk toward DT where the two disagree, the default; averaged; alone; or the gradient domain
  alone; the 5K and 100K timings use the same mode, and the 5K part times ``none`` beside it).

    python tests/benchmarks/bench_character_transfer.py [--json out.json] [--repeat 3]
        [--skip-100k] [--skip-real-face] [--only-real-face] [--guard] [--vertex none|only|mean|agree]

Timings depend on the machine's load (other processes share its cores): say so when quoting.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from kagura.nodes.mesh import demo  # noqa: E402
from kagura.nodes.mesh.character import character_transfer  # noqa: E402
from kagura.nodes.mesh.correspondence import fill_unmatched, marker_correspondence, unmatched_share  # noqa: E402
from kagura.nodes.mesh.gradient import deformation_gradients, triangle_frames  # noqa: E402
from kagura.nodes.mesh.segmentation import hierarchical_segmentation  # noqa: E402
from kagura.nodes.mesh.solver import GradientSolver  # noqa: E402
from kagura.nodes.mesh.transfer import (correspondence_matrix, deformation_transfer, pin_scores,  # noqa: E402
                                        transfer_gradients)
from tests.support import real_face  # noqa: E402

ARKIT = ["eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
         "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
         "eyeSquintRight", "eyeWideRight", "jawForward", "jawLeft", "jawRight", "jawOpen", "mouthClose",
         "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight",
         "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft",
         "mouthStretchRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
         "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft",
         "mouthUpperUpRight", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft",
         "browOuterUpRight", "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft",
         "noseSneerRight", "tongueOut"]


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def rig_of_52(d, seed=0):
    """52 ARKit-named source shapes: the demo's 16 and 36 seeded mixes of them (the timing
    does not depend on what the shapes are)."""
    rng = np.random.default_rng(seed)
    base = d["source_offsets"]
    names16 = list(d["names"])
    extra = [n for n in ARKIT if n not in names16][:52 - len(names16)]
    mixes = rng.uniform(0, 1, (len(extra), len(base))) * (rng.uniform(0, 1, (len(extra), len(base))) < 0.2)
    return names16 + extra, np.concatenate([base, np.einsum("kj,jvc->kvc", mixes, base)])


def setup(d):
    """The demo's correspondence; `unmatched` is the share of target triangles the pairing left
    without a partner, before they are filled with their closest valid source triangle."""
    pairs, unmatched, deformed = marker_correspondence(d["source_points"], d["source_triangles"], d["target_points"],
                                                       d["target_triangles"], d["markers"], fill=False)
    pairs, _ = fill_unmatched(pairs, deformed, d["source_triangles"], d["target_points"], d["target_triangles"])
    M, matched = correspondence_matrix(pairs, len(d["target_triangles"]), len(d["source_triangles"]))
    scores = pin_scores(d["target_triangles"], len(d["target_points"]), d["source_points"], d["source_offsets"],
                        d["source_triangles"], M, matched)
    return pairs, unmatched, M, matched, scores


def bench_5k(repeat, vertex="agree"):
    d = demo.make_demo(seed=0)
    V = len(d["target_points"])
    pairs, unmatched, M, matched, scores = setup(d)
    src, stri, soff = d["source_points"], d["source_triangles"], d["source_offsets"]
    tp, tt = d["target_points"], d["target_triangles"]
    K = len(soff)
    fact = []
    for _ in range(repeat):
        t = time.perf_counter()
        solver = GradientSolver(tp, tt, pin_scores=scores)
        fact.append(time.perf_counter() - t)
    dt_t, dt_c = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        rough = deformation_transfer(src, soff, stri, solver, pairs)
        dt_t.append((time.perf_counter() - t) / K)
        dt_c.append((time.process_time() - c) / K)
    train = [d["names"].index(n) for n in demo.DEFAULT_TRAINING]
    artist = d["artist_offsets"][train]
    labels = hierarchical_segmentation(tp, tt, artist)
    ct_t, ct_c, none_c = [], [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        character_transfer(solver, rough, rough[train], artist, labels, vertex=vertex)
        ct_t.append((time.perf_counter() - t) / K)
        ct_c.append((time.process_time() - c) / K)
        # the gradient domain alone (vertex="none", the split stages' path), in the same run
        c = time.process_time()
        character_transfer(solver, rough, rough[train], artist, labels, vertex="none")
        none_c.append((time.process_time() - c) / K)
    # baseline: build A, A^T A and its factorisation again for every blendshape
    rest_inv = np.linalg.inv(triangle_frames(src, stri))
    t = time.perf_counter()
    for off in soff:
        J = deformation_gradients(src, src + off, stri, rest_inverse=rest_inv)
        GradientSolver(tp, tt, pins=solver.pins).solve(transfer_gradients(J, M, matched))
    refac = (time.perf_counter() - t) / K
    return {
        "vertices_5k": V, "triangles_5k": len(tt), "blendshapes_5k": K, "unmatched_share_5k": unmatched, "unmatched_share_5k_filled": unmatched_share(pairs, len(tt)),
        "backend_5k": solver.backend,
        "factorize_s_5k": min(fact), "dt_per_blendshape_s_5k": min(dt_t), "ct_per_blendshape_s_5k": min(ct_t),
        "ct_over_dt_per_blendshape_ratio_5k": min(ct_t) / min(dt_t), "ct_over_dt_time_ratio_5k": min(ct_t) / min(dt_t),
        # CPU time of this process: on a loaded machine the wall clock waits for other processes
        "dt_per_blendshape_cpu_s_5k": min(dt_c), "ct_per_blendshape_cpu_s_5k": min(ct_c),
        "ct_over_dt_cpu_time_ratio_5k": min(ct_c) / min(dt_c), "ct_vertex_5k": vertex,
        "ct_none_per_blendshape_cpu_s_5k": min(none_c), "ct_none_over_dt_cpu_time_ratio_5k": min(none_c) / min(dt_c),
        "refactorize_per_blendshape_s_5k": refac, "refactorize_over_factorized_dt_ratio_5k": refac / min(dt_t),
        "seed_per_blendshape_s": 13.0, "seed_over_kagura_ct_ratio_5k": 13.0 / (min(dt_t) + min(ct_t)),
    }


def bench_100k(vertex="agree"):
    t0 = time.perf_counter()
    d = demo.make_demo(seed=0, target_spacing=0.00603)
    t_assets = time.perf_counter() - t0
    names, soff = rig_of_52(d)
    tp, tt = d["target_points"], d["target_triangles"]
    stages = {}
    t_all = time.perf_counter()
    cpu_all = time.process_time()
    t = time.perf_counter()
    pairs, unmatched, M, matched, scores = setup(d)
    stages["correspondence_s_100k"] = time.perf_counter() - t
    t = time.perf_counter()
    solver = GradientSolver(tp, tt, pin_scores=scores)
    stages["factorize_s_100k"] = time.perf_counter() - t
    t = time.perf_counter()
    rough = deformation_transfer(d["source_points"], soff, d["source_triangles"], solver, pairs)
    stages["dt_all_52_s_100k"] = time.perf_counter() - t
    train = [names.index(n) for n in demo.DEFAULT_TRAINING]
    artist = d["artist_offsets"][[list(d["names"]).index(n) for n in demo.DEFAULT_TRAINING]]
    t = time.perf_counter()
    labels = hierarchical_segmentation(tp, tt, artist)
    stages["segmentation_s_100k"] = time.perf_counter() - t
    t = time.perf_counter()
    character_transfer(solver, rough, rough[train], artist, labels, vertex=vertex)
    stages["ct_all_52_s_100k"] = time.perf_counter() - t
    total = time.perf_counter() - t_all
    cpu = time.process_time() - cpu_all
    return {"vertices_100k": len(tp), "triangles_100k": len(tt), "blendshapes_100k": len(names),
            "regions_100k": int(labels.max()) + 1, "asset_generation_s_100k": t_assets, **stages,
            "total_s_100k_52": total, "total_cpu_s_100k_52": cpu, "dt_per_blendshape_s_100k": stages["dt_all_52_s_100k"] / len(names),
            "ct_per_blendshape_s_100k": stages["ct_all_52_s_100k"] / len(names), "peak_rss_mb": peak_rss_mb()}


def vertex_map(rough, rough_examples, artist, *, ridge=1.0):
    """The per-vertex baseline: ``A_v = argmin sum_m |A d_mv - t_mv|^2 + ridge |A - I|^2`` (offsets,
    same vertex order), applied to every DT offset [shape=(K, V, 3)]. ``ridge`` in squared mesh
    units (cm^2 on the ICT face; 1.0 was the best of 1e-3 ... 1 on its 4-example cases)."""
    D = np.asarray(rough_examples).transpose(1, 0, 2)
    T = np.asarray(artist).transpose(1, 0, 2)
    G = np.einsum("vmi,vmj->vij", D, D) + ridge * np.eye(3)
    C = np.einsum("vmi,vmj->vij", T, D) + ridge * np.eye(3)
    A = np.linalg.solve(G, C.transpose(0, 2, 1)).transpose(0, 2, 1)
    return np.einsum("vij,kvj->kvi", A, rough)


def _rmse(a, b):
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))


def bench_real_face(*, on_case=print, guard=False, vertex="agree"):
    """CT vs DT vs the vertex map on every real-face case; returns the figures and per-case rows."""
    rows, times = [], {"factorize": [], "dt": [], "ct": []}
    for case in real_face.cases():
        sp_, st, so = case["source"]
        tp, tt = case["target"]
        names, truth = case["names"], case["truth"]
        M, matched = correspondence_matrix(case["pairs"], len(tt), len(st))
        t = time.perf_counter()
        solver = GradientSolver(tp, tt, pin_scores=pin_scores(tt, len(tp), sp_, so, st, M, matched))
        times["factorize"].append(time.perf_counter() - t)
        t = time.perf_counter()
        rough = deformation_transfer(sp_, so, st, solver, case["pairs"])
        times["dt"].append((time.perf_counter() - t) / len(so))
        for n_ex, training in real_face.TRAINING.items():
            idx = [names.index(n) for n in training]
            held = [k for k in range(len(names)) if k not in idx]
            t = time.perf_counter()
            labels = hierarchical_segmentation(tp, tt, truth[idx])
            out, _ = character_transfer(solver, rough, rough[idx], truth[idx], labels, guard=guard,
                                        vertex=vertex)
            times["ct"].append((time.perf_counter() - t) / len(so))
            vm = vertex_map(rough, rough[idx], truth[idx])
            dt_e = np.array([_rmse(rough[k], truth[k]) for k in held])
            ct_e = np.array([_rmse(out[k], truth[k]) for k in held])
            vm_e = np.array([_rmse(vm[k], truth[k]) for k in held])
            worst = int(np.argmax(ct_e / dt_e))
            row = {"kind": case["kind"], "retopologised": case["retopologised"], "examples": n_ex,
                   "dt": dt_e.mean(), "ct": ct_e.mean(), "vertex_map": vm_e.mean(),
                   "ct_over_dt": ct_e.mean() / dt_e.mean(), "ct_over_vertex_map": ct_e.mean() / vm_e.mean(),
                   "worst_ct_over_dt": float(ct_e[worst] / dt_e[worst]), "worst_shape": names[held[worst]],
                   "shapes_over_1.02_dt": int((ct_e > 1.02 * dt_e).sum()),
                   "training_error_over_size": float(np.abs(out[idx] - truth[idx]).max() / np.ptp(tp, axis=0).max())}
            rows.append(row)
            on_case(row)
    res = {"real_face_vertices": len(real_face.load()["source"]),
           "real_face_factorize_s": min(times["factorize"]), "real_face_dt_per_shape_s": min(times["dt"]),
           "real_face_ct_per_shape_s": min(times["ct"])}
    for n_ex in real_face.TRAINING:
        sel = [r for r in rows if r["examples"] == n_ex]
        res[f"real_face_ct_over_dt_rmse_ratio_{n_ex}ex"] = float(np.mean([r["ct_over_dt"] for r in sel]))
        res[f"real_face_ct_over_vertex_map_rmse_ratio_{n_ex}ex"] = float(np.mean([r["ct_over_vertex_map"] for r in sel]))
        res[f"real_face_worst_shape_ct_over_dt_{n_ex}ex"] = max(r["worst_ct_over_dt"] for r in sel)
        res[f"real_face_shapes_over_1p02_dt_{n_ex}ex"] = sum(r["shapes_over_1.02_dt"] for r in sel)
    res["real_face_training_error_over_size"] = max(r["training_error_over_size"] for r in rows)
    return res, rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures as one flat JSON object")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the 5K timings (the best is kept)")
    ap.add_argument("--skip-100k", action="store_true", help="only the 5K-vertex part")
    ap.add_argument("--only-real-face", action="store_true", help="only the real-face part")
    ap.add_argument("--skip-real-face", action="store_true", help="no real-face part (the speed figures only)")
    ap.add_argument("--guard", action="store_true", help="real face: fit the local map per input (likeness guard)")
    ap.add_argument("--vertex", choices=("none", "only", "mean", "agree"), default="agree",
                    help="character_transfer's vertex (the per-vertex maps alone, their mean with CT, that mean "
                         "shrunk where the two disagree: the default, or none: the gradient domain alone), for "
                         "the real face and the 5K / 100K timings")
    args = ap.parse_args(argv)
    res = {}
    if not args.only_real_face:
        res.update(bench_5k(args.repeat, args.vertex))
        res["peak_rss_mb_5k"] = peak_rss_mb()
        if not args.skip_100k:
            res.update(bench_100k(args.vertex))
    if args.skip_real_face:
        pass
    elif real_face.available():
        res.update(bench_real_face(on_case=lambda r: print("  " + ", ".join(
            f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items())), guard=args.guard,
            vertex=args.vertex)[0])
        res["real_face_vertex"] = args.vertex
    else:
        print(f"real face skipped: needs {real_face.DATA} (the project's ../shared real-data folder)")
    width = max(map(len, res))
    print("Character Transfer benchmark (best of %d for the 5K timings)" % args.repeat)
    for k, v in res.items():
        print(f"  {k.ljust(width)}  {v:.4g}" if isinstance(v, float) else f"  {k.ljust(width)}  {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
