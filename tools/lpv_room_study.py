"""`lpv` and `shadowmap` on `room` against Cycles (issue 16's room figures, README "Light
propagation volumes"): the whole image, the walls alone (the fog at 1e-7 /m) and the fog
alone (the image minus that of an absorbing-only fog of the same extinction, for Cycles and
for each method alike), the mean radiance per region (the mesh each pixel's ray hits).

Cycles renders (``--spp`` x 2 seeds, 16 / 1 / 0 diffuse bounces, 128 volume bounces) are
cached in ``--out`` (out/lpv_room by default) and reused; the methods render on the GPU
(device asserted). Extra lpv settings as JSON arguments:

    .venv/bin/python tools/lpv_room_study.py [--width 48] [--spp 512] '{"iterations": 64}' ...

``--equal-error``: instead, the full frame's time against Cycles' at equal error on the
whole image: the fewest Cycles samples (powers of 2, seed 7) whose relative RMSE against the
reference is no larger than `lpv`'s (defaults), then both timed interleaved ``--repeats``
times (`lpv`: pipeline.render on the GPU, everything included; Cycles: its render call).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cli import load_package

load_package()

import numpy as np
from participating_media.core.model import builtin_scenes
from participating_media.core.numerics.marching import surface_hit
from participating_media.operators import pipeline
from participating_media.operators.cycles_reference import render_cycles

REGIONS = {"red wall": ["wall_left"], "green wall": ["wall_right"], "ceiling": ["ceiling"],
           "back wall": ["wall_back_left", "wall_back_right", "wall_back_sill", "wall_back_lintel"],
           "floor": ["floor"], "boxes": ["box_tall", "box_low"]}
SEEDS = (0, 1)


def variants(scene):
    """full; nofog: the fog at 1e-7 /m (Cycles needs a volume); absorb: the same extinction,
    no scattering."""
    fog = scene.media[0]
    ext = float(np.mean(np.asarray(fog.sigma_s) + np.asarray(fog.sigma_a)))
    return {"full": scene, "nofog": replace(scene, media=(replace(fog, sigma_s=1e-7, sigma_a=1e-7),)),
            "absorb": replace(scene, media=(replace(fog, sigma_s=1e-7, sigma_a=ext),))}


def cycles(out: Path, name: str, scene, bounces: int, spp: int) -> list[np.ndarray]:
    imgs = []
    for seed in SEEDS:
        path = out / f"cycles_{name}_{scene.camera.width}_db{bounces}_s{seed}_{spp}.npy"
        if not path.exists():
            t = time.time()
            img, _ = render_cycles(scene, spp=spp, seed=seed, diffuse_bounces=bounces, check_black=False)
            np.save(path, img)
            print(f"  (Cycles {name} {bounces} bounces seed {seed}: {time.time() - t:.0f} s)", flush=True)
        imgs.append(np.load(path)[..., :3])
    return imgs


def rel_rmse(a, ref) -> float:
    return float(np.sqrt(np.mean((a - ref) ** 2)) / ref.mean())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=48)
    ap.add_argument("--spp", type=int, default=512)
    ap.add_argument("--steps", type=int, default=32)
    ap.add_argument("--out", default="out/lpv_room")
    ap.add_argument("--equal-error", action="store_true")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("settings", nargs="*", help="extra lpv settings, JSON objects")
    a = ap.parse_args()
    if a.equal_error:
        return equal_error(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    w, h = a.width, round(a.width * 3 / 4)
    scene = builtin_scenes.build("room", w, h)
    o, d = (x.reshape(-1, 3) for x in scene.camera.rays())
    _, _, _, mesh = surface_hit(scene, o, d, with_mesh=True)
    names = [m.name for m in scene.meshes]
    masks = {k: np.isin(mesh, [names.index(v) for v in vs]).reshape(h, w) for k, vs in REGIONS.items()}
    runs = [("shadowmap", {}), ("lpv", {})] + [("lpv", json.loads(s)) for s in a.settings]
    images = {}
    print(f"room {w}x{h}, Cycles {a.spp} spp x {len(SEEDS)} seeds, methods on the GPU at {a.steps} steps, "
          f"load {os.getloadavg()[0]:.1f}")
    for vname, sc in variants(scene).items():
        refs = {b: cycles(out, vname, sc, b, a.spp) for b in ((16, 1, 0) if vname != "absorb" else (16, 0))}
        ref = np.mean(refs[16], axis=0)
        noise = np.sqrt(np.mean((refs[16][0] - refs[16][1]) ** 2) / 2) / ref.mean() / np.sqrt(len(SEEDS))
        print(f"--- {vname} (Cycles' two-seed mean's own noise {100 * noise:.1f}% relative RMSE, removed in "
              "quadrature: excess)")
        rows = [(f"Cycles, {b} diffuse bounces", np.mean(refs[b], axis=0)) for b in refs]
        for method, p in runs:
            t = time.time()
            r = pipeline.render(sc, method, "gpu", {"steps": a.steps, **p})
            assert r.device == "gpu", r.warnings
            label = f"{method} {json.dumps(p)} ({time.time() - t:.0f} s)" if p or method == "lpv" else method
            images[(method, json.dumps(p), vname)] = r.image[..., :3]
            rows.append((label, r.image[..., :3]))
        images[("cycles", "16", vname)] = ref
        if vname != "absorb":
            images[("cycles", "0", vname)] = np.mean(refs[0], axis=0)
        for label, img in rows:
            e = rel_rmse(img, ref)
            regions = " | ".join(f"{k} {img[m].mean():.4f}" for k, m in masks.items())
            print(f"{label:48s} mean/Cycles {img.mean() / ref.mean():.2f} | excess rel. RMSE "
                  f"{100 * np.sqrt(max(e * e - noise * noise, 0.0)):.1f}% | {regions}", flush=True)
    print("--- the fog's scattering (full minus absorb), against Cycles' 16 bounces")
    fog_ref = images[("cycles", "16", "full")] - images[("cycles", "16", "absorb")]
    print(f"{'Cycles, 16 diffuse bounces':48s} mean {fog_ref.mean():.5f}")
    for method, p in runs:
        key = json.dumps(p)
        f = images[(method, key, "full")] - images[(method, key, "absorb")]
        print(f"{method + ' ' + key:48s} mean {f.mean():.5f} ({f.mean() / fog_ref.mean():.2f} of Cycles') | "
              f"rel. RMSE {100 * rel_rmse(f, fog_ref):.0f}%", flush=True)


def equal_error(a) -> None:
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = builtin_scenes.build("room", a.width, round(a.width * 3 / 4))
    ref = np.mean(cycles(out, "full", scene, 16, a.spp), axis=0)
    params = {"steps": a.steps}
    lpv_img = pipeline.render(scene, "lpv", "gpu", params).image[..., :3]
    target = rel_rmse(lpv_img, ref)
    print(f"lpv's relative RMSE against Cycles {a.spp} spp x 2: {100 * target:.1f}% (load {os.getloadavg()[0]:.1f})")
    spp = 1
    while True:
        img, _ = render_cycles(scene, spp=spp, seed=7, check_black=False)
        e = rel_rmse(img[..., :3], ref)
        print(f"  Cycles {spp} spp: {100 * e:.1f}%", flush=True)
        if e <= target or spp >= a.spp // 4:
            break
        spp *= 2
    t_lpv, t_cold, t_cyc = [], [], []
    for _ in range(a.repeats):
        pipeline.STATES.clear()  # cold: shadow maps and RSM prepared again, as Cycles builds its scene again
        t = time.perf_counter()
        r = pipeline.render(scene, "lpv", "gpu", params)
        t_cold.append(time.perf_counter() - t)
        assert r.device == "gpu", r.warnings
        t = time.perf_counter()
        pipeline.render(scene, "lpv", "gpu", params)  # warm: the prepared state reused (a moving camera)
        t_lpv.append(time.perf_counter() - t)
        t = time.perf_counter()
        render_cycles(scene, spp=spp, seed=7, check_black=False)
        t_cyc.append(time.perf_counter() - t)
    print(f"equal error ({100 * target:.1f}%), best of {a.repeats} interleaved: Cycles {spp} spp {min(t_cyc):.2f} s; "
          f"lpv cold {min(t_cold):.2f} s ({min(t_cyc) / min(t_cold):.2f}x Cycles' speed), warm {min(t_lpv):.2f} s "
          f"({min(t_cyc) / min(t_lpv):.2f}x), at load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
