"""auto's held-out validation: scene variants the model was not fitted on, and the verdict.

``VARIANTS`` are generated from the built-in scenes by changing what the model's features
measure: density (optical depth), albedo, anisotropy, light position or sun direction, grid
size (block averaging), view size, and an imported OpenVDB grid (``vdb``: the command
reads the file and hands the grid in; core does not read files). None of them is a
training scene (the model is fitted on the built-in scenes as they are).

For every variant the command (commands/auto_validate.py) renders the full solution
(``reference``, two seeds; its noise floor f = rel_rmse(a, b) / 2) and brute-forces every
candidate of the model (every method and setting with rows, in its valid range). A
candidate's error is measured beyond the reference's noise, removed in quadrature:
e = sqrt(max(0, e_measured^2 - f^2)) (``beyond_noise``).

``verdict`` then judges auto's choice per (variant, budget):

- *met*: the chosen setting's measured error is within the budget;
- *time ok*: its measured time is within ``TIME_FACTOR`` x the time of the cheapest
  brute-force setting whose measured error meets the budget;
- when no setting meets the budget, the case is right when auto said so (not met);
- ``budgets_for``: 5% and 20% everywhere, 1% where multiple scattering adds less than 1%
  (single_reference against reference, beyond the noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..model import builtin_scenes
from ..model.lights import PointLight, SunLight

#: the chosen setting's time may be this many times the cheapest setting meeting the budget
TIME_FACTOR = 2.0
#: budgets on every variant, and the tight one where multiple scattering adds less than it
BUDGETS = (0.05, 0.20)
TIGHT_BUDGET = 0.01


@dataclass(frozen=True)
class Variant:
    """A scene variant: ``base`` (a built-in scene, or "vdb") with changes.

    density: factor on sigma_s and sigma_a; albedo: sigma_s / sigma_t (sigma_t kept); g: the
    phase asymmetry; sun: (elevation, azimuth) degrees of every sun; move: metres added to
    every point light's position; block: the grid block-averaged by this factor; width:
    image width (height keeps the aspect)."""

    name: str
    base: str
    density: float = 1.0
    albedo: float | None = None
    g: float | None = None
    sun: tuple | None = None
    move: tuple | None = None
    block: int = 1
    width: int = 24

    def describe(self) -> str:
        parts = [self.base]
        if self.density != 1.0:
            parts.append(f"density x{self.density:g}")
        if self.albedo is not None:
            parts.append(f"albedo {self.albedo:g}")
        if self.g is not None:
            parts.append(f"g {self.g:g}")
        if self.sun is not None:
            parts.append(f"sun at {self.sun[0]:g} deg elevation, {self.sun[1]:g} azimuth")
        if self.move is not None:
            parts.append(f"lights moved by {tuple(self.move)} m")
        if self.block > 1:
            parts.append(f"grid /{self.block}")
        parts.append(f"{self.width} px wide")
        return ", ".join(parts)


VARIANTS = (
    Variant("fog_thin", "fog_point", density=0.3),
    Variant("smoke_half", "smoke", density=0.5),
    Variant("vdb_grey", "vdb", albedo=0.5),
    Variant("smoke_albedo_05", "smoke", albedo=0.5),
    Variant("shafts_thin", "shafts", density=0.5),
    Variant("street_dark", "street", albedo=0.4),
    Variant("fog_dark", "fog_point", albedo=0.3),
    Variant("smoke_faint", "smoke", albedo=0.05, density=0.3),
    Variant("smoke_forward", "smoke", g=0.7),
    Variant("smoke_grid32", "smoke", block=2),
    Variant("fog_faint", "fog_point", albedo=0.05, density=0.5),
    Variant("smoke_high_sun", "smoke", sun=(70.0, 200.0)),
    Variant("smoke_occluded_dark", "smoke_occluded", albedo=0.6),
    Variant("smoke_detail_thin", "smoke_detail", density=0.5, albedo=0.7),
    Variant("cloud_thin", "cloud", density=0.25),
    Variant("fog_moved_32px", "fog_point", move=(1.0, -1.5, 0.5), width=32),
    Variant("smoke_double", "smoke", density=2.0),
    Variant("smoke_albedo_01", "smoke", albedo=0.1),
    Variant("shafts_forward", "shafts", g=0.7, albedo=0.5),
    Variant("street_lamp_moved", "street", move=(-2.0, -1.0, 0.8), density=0.6),
    Variant("smoke_32px", "smoke", width=32, albedo=0.7),
    Variant("smoke_detail_grid64", "smoke_detail", block=2, width=16),
    Variant("vdb_dense", "vdb", density=4.0, albedo=0.9),
    Variant("cloud_grey", "cloud", albedo=0.8, g=0.5),
    Variant("smoke_albedo_002", "smoke", albedo=0.02),
)

#: the second held-out set (session 5), written down on 2026-12-22 at 06:50 UTC before any
#: of it was rendered and before model v4 was fitted: other seeds of change than the first
#: set (back-scattering g, low suns, coarser grids, the room, denser and thinner scenes, the
#: VDB at other albedos and sizes). Model v4 is judged on it once.
VARIANTS_S5 = (
    Variant("fog_dense", "fog_point", density=2.0),
    Variant("fog_back", "fog_point", g=-0.4),
    Variant("fog_albedo_06_20px", "fog_point", albedo=0.6, width=20),
    Variant("fog_lights_up", "fog_point", move=(0.5, 1.0, 2.0)),
    Variant("smoke_thin_03", "smoke", density=0.3),
    Variant("smoke_albedo_03", "smoke", albedo=0.3),
    Variant("smoke_back", "smoke", g=-0.3),
    Variant("smoke_low_sun", "smoke", sun=(15.0, 60.0)),
    Variant("smoke_grid16", "smoke", block=4),
    Variant("smoke_dense_28px", "smoke", density=1.5, width=28),
    Variant("smoke_detail_dark", "smoke_detail", albedo=0.3),
    Variant("smoke_detail_dense_20px", "smoke_detail", density=1.5, width=20),
    Variant("smoke_occluded_thin", "smoke_occluded", density=0.5),
    Variant("smoke_occluded_forward", "smoke_occluded", g=0.6, albedo=0.8),
    Variant("shafts_dark", "shafts", albedo=0.3),
    Variant("shafts_dense", "shafts", density=1.5),
    Variant("street_thin", "street", density=0.4),
    Variant("street_forward", "street", g=0.6),
    Variant("cloud_dark", "cloud", albedo=0.5),
    Variant("cloud_half_20px", "cloud", density=0.5, width=20),
    Variant("room_thin_16px", "room", density=0.5, width=16),
    Variant("room_dark_16px", "room", albedo=0.4, width=16),
    Variant("vdb_thin", "vdb", density=0.5, albedo=0.7),
    Variant("vdb_forward_20px", "vdb", albedo=0.8, g=0.5, width=20),
)

#: the third held-out set (session 6), written down on 2026-12-22 at 09:30 UTC before any of
#: it was rendered: the committed model (version 4.1, fitted before s5 was rendered, its time
#: data fixed after) is judged on it once. New seeds of change, and faint variants (albedo
#: 0.01-0.05) where multiple scattering should add under 1%, so the 1% budget is judged too.
VARIANTS_S6 = (
    Variant("fog_g03", "fog_point", density=0.6, g=0.3),
    Variant("fog_albedo_002", "fog_point", albedo=0.02),
    Variant("fog_moved_16px", "fog_point", move=(-1.0, 0.5, -0.5), width=16),
    Variant("smoke_07_06", "smoke", density=0.7, albedo=0.6),
    Variant("smoke_sun_35", "smoke", sun=(35.0, 120.0)),
    Variant("smoke_g04", "smoke", g=0.4),
    Variant("smoke_albedo_001", "smoke", albedo=0.01),
    Variant("smoke_grid32_grey", "smoke", block=2, albedo=0.5),
    Variant("smoke_detail_faint", "smoke_detail", density=0.5, albedo=0.03),
    Variant("smoke_detail_back", "smoke_detail", g=-0.2),
    Variant("smoke_detail_low_sun_16px", "smoke_detail", sun=(20.0, 300.0), width=16),
    Variant("smoke_occluded_dense_dark", "smoke_occluded", density=1.3, albedo=0.4),
    Variant("shafts_g04", "shafts", density=0.7, g=0.4),
    Variant("shafts_faint", "shafts", albedo=0.05),
    Variant("street_dense", "street", density=1.3, albedo=0.6),
    Variant("street_lamp_side", "street", move=(1.0, 1.0, 0.0)),
    Variant("cloud_07", "cloud", density=0.7, albedo=0.7),
    Variant("cloud_low_sun", "cloud", sun=(30.0, 90.0)),
    Variant("room_forward_16px", "room", g=0.5, width=16),
    Variant("vdb_dense_grey", "vdb", density=2.0, albedo=0.6),
    Variant("vdb_faint", "vdb", albedo=0.03),
    Variant("vdb_back_16px", "vdb", g=-0.3, width=16),
)

#: the fourth held-out set (session 7), written down on 2026-12-22 at 11:55 UTC before any of
#: it was rendered and before the next model (a gap term for the light surfaces reflect) was
#: designed: combinations not tried before, more of the mesh scenes (shafts, street, room,
#: smoke_occluded) where the third set's error misses were, and faint variants for the 1% budget.
VARIANTS_S7 = (
    Variant("fog_14_g02", "fog_point", density=1.4, g=0.2),
    Variant("fog_faint_08", "fog_point", density=0.8, albedo=0.04),
    Variant("fog_moved_up_20px", "fog_point", move=(0.5, -0.5, 1.0), albedo=0.7, width=20),
    Variant("smoke_04_08", "smoke", density=0.4, albedo=0.8),
    Variant("smoke_sun_50", "smoke", sun=(50.0, 330.0)),
    Variant("smoke_g02_dark", "smoke", g=0.2, albedo=0.4),
    Variant("smoke_faint_12", "smoke", density=1.2, albedo=0.015),
    Variant("smoke_grid16_g03", "smoke", block=4, g=0.3),
    Variant("smoke_detail_08_05", "smoke_detail", density=0.8, albedo=0.5),
    Variant("smoke_detail_grid_20px", "smoke_detail", block=2, albedo=0.8, width=20),
    Variant("smoke_occluded_g03", "smoke_occluded", density=0.7, g=0.3),
    Variant("smoke_occluded_faint", "smoke_occluded", albedo=0.03),
    Variant("shafts_12_015", "shafts", density=1.2, albedo=0.15),
    Variant("shafts_back_20px", "shafts", g=-0.2, width=20),
    Variant("street_dark_02", "street", albedo=0.2),
    Variant("street_moved_g03", "street", density=0.8, g=0.3, move=(0.5, 0.0, 0.5)),
    Variant("cloud_bright_thin", "cloud", density=0.5, albedo=0.9),
    Variant("cloud_sun_45_g03", "cloud", g=0.3, sun=(45.0, 200.0)),
    Variant("room_dense_16px", "room", density=1.5, width=16),
    Variant("room_dark_01_16px", "room", albedo=0.1, width=16),
    Variant("vdb_07_04", "vdb", density=0.7, albedo=0.4),
    Variant("vdb_faint_dense_16px", "vdb", density=2.0, albedo=0.02, width=16),
    Variant("vdb_grid_g04", "vdb", block=2, g=0.4),
)

#: the fifth held-out set (session 7), written down on 2026-12-22 at 12:31 UTC before any of it
#: was rendered and before auto measured any own error at run time (the design after the fourth
#: set's verdict): other combinations again, dense and coarse grids among them.
VARIANTS_S8 = (
    Variant("fog_dense_back", "fog_point", density=1.8, g=-0.2),
    Variant("fog_albedo_05_moved", "fog_point", albedo=0.5, move=(-0.5, 1.0, 0.0)),
    Variant("fog_faint_thin_20px", "fog_point", density=0.5, albedo=0.03, width=20),
    Variant("smoke_dense_dark", "smoke", density=2.5, albedo=0.2),
    Variant("smoke_sun_25_g05", "smoke", sun=(25.0, 250.0), g=0.5),
    Variant("smoke_grid32_dense", "smoke", block=2, density=2.0),
    Variant("smoke_faint_dense", "smoke", density=2.0, albedo=0.01),
    Variant("smoke_thin_bright_20px", "smoke", density=0.3, albedo=0.9, width=20),
    Variant("smoke_detail_dense", "smoke_detail", density=2.0, albedo=0.6),
    Variant("smoke_detail_g05", "smoke_detail", g=0.5, albedo=0.4),
    Variant("smoke_occluded_dense", "smoke_occluded", density=1.6),
    Variant("smoke_occluded_back_20px", "smoke_occluded", g=-0.3, albedo=0.5, width=20),
    Variant("shafts_thin_g06", "shafts", density=0.4, g=0.6),
    Variant("shafts_dark_03", "shafts", albedo=0.3, density=0.8),
    Variant("street_faint", "street", albedo=0.05),
    Variant("street_dense_back", "street", density=1.5, g=-0.2),
    Variant("cloud_dark_dense", "cloud", density=1.5, albedo=0.4),
    Variant("cloud_thin_g07", "cloud", density=0.3, g=0.7),
    Variant("room_g03_16px", "room", g=0.3, albedo=0.6, width=16),
    Variant("vdb_dense_dark", "vdb", density=3.0, albedo=0.3),
    Variant("vdb_grid4_16px", "vdb", block=4, albedo=0.7, width=16),
    Variant("vdb_faint_20px", "vdb", density=1.5, albedo=0.015, width=20),
)

#: the sixth held-out set (session 8), written down on 2026-12-22 at 14:22 UTC before any of it
#: was rendered and before the next change to auto (measuring the gap at run time) was designed
#: or studied: other combinations again, light positions and sun angles not tried, mid albedos
#: where single scattering meets a budget by a hair, and faint variants for the 1% budget.
VARIANTS_S9 = (
    Variant("fog_12_g04_20px", "fog_point", density=1.2, g=0.4, width=20),
    Variant("fog_dark_moved", "fog_point", albedo=0.25, move=(1.0, 0.5, -0.5)),
    Variant("fog_faint_dense", "fog_point", density=1.6, albedo=0.02),
    Variant("smoke_06_g_back", "smoke", density=0.6, g=-0.4),
    Variant("smoke_sun_60_dark", "smoke", sun=(60.0, 20.0), albedo=0.35),
    Variant("smoke_grid16_dense", "smoke", block=4, density=1.8, albedo=0.7),
    Variant("smoke_albedo_015_20px", "smoke", albedo=0.15, width=20),
    Variant("smoke_faint_thin", "smoke", density=0.6, albedo=0.02),
    Variant("smoke_detail_sun_40", "smoke_detail", sun=(40.0, 150.0), albedo=0.6),
    Variant("smoke_detail_faint_dense", "smoke_detail", density=1.8, albedo=0.02),
    Variant("smoke_occluded_thin_bright", "smoke_occluded", density=0.4, albedo=0.9),
    Variant("smoke_occluded_g05_dark", "smoke_occluded", g=0.5, albedo=0.3),
    Variant("shafts_bright_20px", "shafts", albedo=0.9, density=0.6, width=20),
    Variant("shafts_faint_dense", "shafts", density=1.5, albedo=0.03),
    Variant("street_g05_dark", "street", g=0.5, albedo=0.3),
    Variant("street_thin_moved", "street", density=0.5, move=(-1.0, 0.5, 0.3)),
    Variant("cloud_sun_20", "cloud", sun=(20.0, 300.0), albedo=0.6),
    Variant("cloud_dense_back", "cloud", density=1.8, g=-0.2, albedo=0.5),
    Variant("room_thin_bright_16px", "room", density=0.4, albedo=0.9, width=16),
    Variant("vdb_05_g06", "vdb", density=0.5, g=0.6, albedo=0.6),
    Variant("vdb_grid2_dense_20px", "vdb", block=2, density=2.5, albedo=0.5, width=20),
    Variant("vdb_faint_thin", "vdb", density=0.6, albedo=0.01),
)

#: the seventh held-out set (session 8), written down on 2026-12-22 at 15:06 UTC before any of it
#: was rendered, after the sixth set judged the gap and truth probes and before anything is judged
#: with the per-method factor on unmeasured settings (truth_probe.method_factors): other
#: combinations again, every built-in scene, faint variants for the 1% budget.
VARIANTS_S10 = (
    Variant("fog_07_g06", "fog_point", density=0.7, g=0.6),
    Variant("fog_dense_dark_16px", "fog_point", density=2.2, albedo=0.35, width=16),
    Variant("fog_faint_moved", "fog_point", albedo=0.03, move=(0.0, -1.0, 1.0)),
    Variant("smoke_13_g03_bright", "smoke", density=1.3, g=0.3, albedo=0.85),
    Variant("smoke_sun_30_back", "smoke", sun=(30.0, 100.0), g=-0.2),
    Variant("smoke_grid32_thin_20px", "smoke", block=2, density=0.5, width=20),
    Variant("smoke_albedo_025_dense", "smoke", albedo=0.25, density=1.5),
    Variant("smoke_faint_grid16", "smoke", block=4, albedo=0.02),
    Variant("smoke_detail_thin_g04", "smoke_detail", density=0.6, g=0.4),
    Variant("smoke_detail_dark_16px", "smoke_detail", albedo=0.2, width=16),
    Variant("smoke_occluded_07_g02", "smoke_occluded", density=0.7, g=0.2, albedo=0.7),
    Variant("smoke_occluded_faint_dense", "smoke_occluded", density=1.5, albedo=0.02),
    Variant("shafts_g03_dark", "shafts", g=0.3, albedo=0.45),
    Variant("shafts_thin_bright_16px", "shafts", density=0.3, albedo=0.9, width=16),
    Variant("street_dense_dark", "street", density=1.4, albedo=0.35),
    Variant("street_faint_moved", "street", albedo=0.04, move=(1.0, -0.5, 0.2)),
    Variant("cloud_thin_dark", "cloud", density=0.4, albedo=0.5),
    Variant("cloud_sun_60_g05", "cloud", sun=(60.0, 45.0), g=0.5),
    Variant("room_dense_dark_16px", "room", density=1.3, albedo=0.3, width=16),
    Variant("vdb_dense_g03", "vdb", density=2.0, g=0.3, albedo=0.7),
    Variant("vdb_grid2_thin_16px", "vdb", block=2, density=0.4, width=16),
    Variant("vdb_faint_g05", "vdb", albedo=0.02, g=0.5),
)

#: the held-out sets by name (cli.py auto-validate --set); "s4" is the first (model v3 was
#: designed after seeing its results), "s5" the second, "s6" the third, "s7" the fourth, "s8" the fifth, "s9" the sixth, "s10" the seventh
SETS = {"s4": VARIANTS, "s5": VARIANTS_S5, "s6": VARIANTS_S6, "s7": VARIANTS_S7, "s8": VARIANTS_S8, "s9": VARIANTS_S9, "s10": VARIANTS_S10}
#: every variant by name, for judging a saved run of any set
ALL_VARIANTS = VARIANTS + VARIANTS_S5 + VARIANTS_S6 + VARIANTS_S7 + VARIANTS_S8 + VARIANTS_S9 + VARIANTS_S10


def _medium(m, v: Variant):
    sigma_s, sigma_a = m.sigma_s * v.density, m.sigma_a * v.density
    if v.albedo is not None:
        t = sigma_s + sigma_a
        sigma_s, sigma_a = v.albedo * t, (1.0 - v.albedo) * t
    density = m.density
    if v.block > 1:
        density = density.block_averaged(v.block)
    return replace(m, density=density, sigma_s=sigma_s, sigma_a=sigma_a, g=m.g if v.g is None else float(v.g))


def _light(light, v: Variant):
    if isinstance(light, SunLight) and v.sun is not None:
        return replace(light, direction=builtin_scenes.sun_direction(*v.sun))
    if isinstance(light, PointLight) and v.move is not None:
        return replace(light, position=np.asarray(light.position, float) + np.asarray(v.move, float))
    return light


def build_variant(v: Variant, vdb_medium=None):
    """The Scene of ``v``; ``vdb_medium`` (a Medium on the imported grid) for base "vdb"."""
    from ..errors import InputError
    from ..model.framing import framed_scene, framing_camera

    if v.base == "vdb":
        if vdb_medium is None:
            raise InputError(f"variant {v.name} needs the imported VDB grid (--vdb)")
        # framed on the grid's non-zero voxels: the file's grid box is mostly empty
        lo, hi = vdb_medium.density.support()
        base = framed_scene([vdb_medium], 64, 64, name="vdb")
        scene = replace(base, camera=framing_camera(lo, hi, 64, 64))
    else:
        scene = builtin_scenes.build(v.base)
    cam = scene.camera
    scene = scene.with_resolution(v.width, max(1, round(v.width * cam.height / cam.width)))
    return replace(scene, media=tuple(_medium(m, v) for m in scene.media),
                   lights=tuple(_light(light, v) for light in scene.lights), name=v.name,
                   description=v.describe())


def beyond_noise(measured: float, floor: float) -> float:
    """The error beyond the reference's own noise, removed in quadrature."""
    return math.sqrt(max(0.0, measured * measured - floor * floor))


def budgets_for(ms_gap: float | None) -> tuple:
    """5% and 20%, and 1% where multiple scattering adds less than 1% (ms_gap: the error of
    the converged single scattering against the full solution, beyond the noise)."""
    return ((TIGHT_BUDGET,) if ms_gap is not None and ms_gap < TIGHT_BUDGET else ()) + BUDGETS


def cheapest_meeting(candidates: list[dict], budget: float) -> dict | None:
    """The brute-force winner: the fastest candidate whose measured error meets the budget."""
    ok = [c for c in candidates if c["error"] <= budget]
    return min(ok, key=lambda c: c["seconds"]) if ok else None


def verdict(candidates: list[dict], chosen_key: str, chosen_met: bool, budget: float, pruned=(), pairs=None) -> dict:
    """One case: the chosen candidate (by key) against brute force. ``candidates``: dicts with
    key, error (beyond noise), seconds. ``right`` is the 9-in-10 criterion: error within
    budget (or, when nothing meets it, auto saying so); ``time_ok``: within TIME_FACTOR of the
    cheapest meeting the budget. A chosen setting that was not measured (``pruned``: predicted
    far slower than settings meeting every budget) counts as a failure on both. ``pairs``:
    {"chosen|best": {"chosen": [s...], "best": [s...]}}, the two re-timed interleaved in one
    process (fair_pair): when the chosen and the brute-force cheapest differ, the time ratio
    is the ratio of those medians (the same load for both), not of the separate medians."""
    by_key = {c["key"]: c for c in candidates}
    best = cheapest_meeting(candidates, budget)
    mine = by_key.get(chosen_key)
    out = {"budget": budget, "chosen": chosen_key, "chosen_predicted_met": bool(chosen_met),
           "best": best["key"] if best else None, "best_error": best["error"] if best else None,
           "best_seconds": best["seconds"] if best else None,
           "chosen_error": mine["error"] if mine else None, "chosen_seconds": mine["seconds"] if mine else None}
    if mine is None:
        out.update(right=False, within_budget=False, time_ok=False, time_ratio=None,
                   note="the chosen setting was pruned (predicted far slower): a failure" if chosen_key in pruned
                   else "the chosen setting was not measured: a failure")
        return out
    within = mine["error"] <= budget
    if best is None:
        out.update(within_budget=within, right=not chosen_met, time_ok=True, time_ratio=None,
                   note="no setting meets the budget" + (": auto said so" if not chosen_met else
                                                          ": auto predicted it met"))
        return out
    a, b, note = mine["seconds"], best["seconds"], ""
    pair = (pairs or {}).get(pair_key(chosen_key, best["key"])) if chosen_key != best["key"] else None
    if pair:
        a, b = float(np.median(pair["chosen"])), float(np.median(pair["best"]))
        out.update(paired_chosen_seconds=a, paired_best_seconds=b, paired_load=pair.get("load"))
        note = f"re-timed interleaved, {len(pair['chosen'])} rounds"
    ratio = a / b if b > 0 else float("inf")
    out.update(within_budget=within, right=within, time_ok=within and ratio <= TIME_FACTOR, time_ratio=ratio,
               note=note)
    return out


def pair_key(chosen_key: str, best_key: str) -> str:
    return f"{chosen_key} | {best_key}"


def summary(cases: list[dict]) -> dict:
    """Counts over the cases: right (within budget, or a budget nothing meets said so), time
    within TIME_FACTOR of brute force (of the cases where some setting meets the budget)."""
    n = len(cases)
    right = sum(c["right"] for c in cases)
    meetable = [c for c in cases if c["best"] is not None]
    time_ok = sum(c["time_ok"] for c in meetable)
    return {"cases": n, "right": right, "right_fraction": right / n if n else 0.0,
            "meetable": len(meetable), "time_ok": time_ok,
            "time_ok_fraction": time_ok / len(meetable) if meetable else 0.0,
            "unmeetable": n - len(meetable),
            "unmeetable_said": sum(1 for c in cases if c["best"] is None and c["right"])}
