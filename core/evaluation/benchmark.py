"""The pure parts of the benchmark: the reference cache, records, chart data, the report.

The runner (commands/bench.py) renders through operators/pipeline.py and hands its results
here; nothing in this module imports bpy or gpu (matplotlib is imported only to draw).

Reference cache
    ONE folder outside the checkout, the one tools/setup.sh uses:
    ``$PM_CACHE``, else ``$XDG_CACHE_HOME/participating-media``, else
    ``~/.cache/participating-media``; references live in its ``references/`` subfolder, one
    ``<key>.npz`` (image, optional stderr) + ``<key>.json`` (method, params, info, scene) per
    entry, key = sha256 of Scene.fingerprint() + method name + its parameters. Delete the
    folder to recompute everything.

Reference quality
    ``MethodSpec.quality_params[quality]`` are the parameters each reference runs with.
    A stochastic reference (the path tracer ``reference``) is rendered twice with
    independent seeds (SEEDS), each with half the samples; the cached reference is their
    mean and its noise floor is rel_rmse(a, b) / 2 (the mean of two independent estimates
    has 1/sqrt(2) of one's error, and a - b has sqrt(2) times it). A deterministic reference
    reports its own error estimate (info["error_estimate"]) as its floor.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..cache import cache_dir

#: the seeds of the two runs of a stochastic reference (MethodSpec.stochastic)
SEEDS = (1000, 1001)


def reference_dir() -> Path:
    return cache_dir() / "references"


def _jsonable(params: dict) -> dict:
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in sorted(params.items())}


def cache_key(scene, method: str, params: dict) -> str:
    h = hashlib.sha256()
    h.update(scene.fingerprint().encode())
    h.update(method.encode())
    h.update(json.dumps(_jsonable(params), sort_keys=True, default=str).encode())
    return h.hexdigest()[:24]


def load_reference(key: str):
    """(image, info) from the cache, or None. info["stderr"] is restored when stored."""
    base = reference_dir() / key
    npz, meta = base.with_suffix(".npz"), base.with_suffix(".json")
    if not (npz.is_file() and meta.is_file()):
        return None
    try:
        with np.load(npz) as data:
            image = data["image"].astype(np.float32)
            stderr = data["stderr"].astype(np.float32) if "stderr" in data else None
        info = json.loads(meta.read_text())["info"]
    except (OSError, ValueError, KeyError):
        return None  # a damaged entry is recomputed
    if stderr is not None:
        info["stderr"] = stderr
    return image, info


def store_reference(key: str, image, info: dict, describe: dict) -> Path:
    d = reference_dir()
    d.mkdir(parents=True, exist_ok=True)
    arrays = {"image": np.asarray(image, np.float32)}
    if isinstance(info.get("stderr"), np.ndarray):
        arrays["stderr"] = info["stderr"].astype(np.float32)
    tmp = d / f"{key}.tmp.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, d / f"{key}.npz")
    plain = {k: v for k, v in info.items() if not isinstance(v, np.ndarray)}
    (d / f"{key}.json").write_text(json.dumps({**describe, "info": plain}, indent=1, default=float))
    return d / f"{key}.npz"


# --------------------------------------------------------------------------- records


@dataclass
class Record:
    """One row of the benchmark: one scene x method x quality setting."""

    scene: str
    method: str
    device: str
    params: dict
    seconds: float
    rel_rmse: float | None
    p95: float | None
    flip: float | None
    reference: str
    bias: float | None = None
    noise_floor: float = 0.0
    rel_rmse_scored: float | None = None
    first_seconds: float | None = None
    one_time_seconds: float | None = None
    shaders_compiled: int = 0
    width: int = 0
    height: int = 0
    peer: bool = False
    warnings: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        d = asdict(self)
        d["params"] = _jsonable(d["params"])
        return d


#: the full solution (all orders of scattering): the main row of the chart measures every
#: method against it, so a single-scattering method's missing orders show as a floor
FULL_SOLUTION = "reference"


#: a reduced-size full solution whose resampling floor (bench.py) is above this says nothing
#: about an image (fog_point at 64 px: one pixel ray past a lamp holds most of the image's norm,
#: floor 4.8): those comparisons are left off the chart, and the notes say so
MAX_RESAMPLE_FLOOR = 0.5


def error_against(r: dict, against: str) -> float | None:
    """A record's error on one row of the chart: ``"full"`` against the full solution
    (its own scored error when its reference is the full solution, else
    extra["rel_rmse_vs_reference"]); ``"own"`` against the method's own reference
    (single_reference for single scattering, the emission-absorption reference, ...). None
    where the full solution was reduced to a width whose resampling floor is over
    MAX_RESAMPLE_FLOOR (the comparison measures the resampling, not the image)."""
    extra = r.get("extra", {})
    own = r.get("rel_rmse_scored", r.get("rel_rmse"))
    if r.get("reference") == FULL_SOLUTION:
        # against a reduced full solution that cannot tell this scene's images apart: no point
        return None if extra.get("resample_floor", 0.0) > MAX_RESAMPLE_FLOOR else own
    if against == "own":
        return own
    if extra.get("full_resample_floor", 0.0) > MAX_RESAMPLE_FLOOR:
        return None
    return extra.get("rel_rmse_vs_reference")


def curve_label(r: dict, against: str) -> str:
    """'method (device)', ', 1 bounce' for Cycles limited to single scattering, 'vs its
    reference' on the own-reference row; peers (Cycles) start with 'peer: '."""
    bounce = ", 1 bounce" if r.get("params", {}).get("single") else ""
    vs = f" vs {r['reference']}" if against == "own" else ""
    return f"{'peer: ' if r.get('peer') else ''}{r['method']}{bounce} ({r['device']}){vs}"


def curves(records: list[dict], against: str = "full") -> dict:
    """{scene: {curve label: [(seconds, error), ...] in sweep order}} for one chart row
    (error_against). The full solution itself is not a curve on the full row when it
    is only the ground truth."""
    out: dict = {}
    for r in records:
        err = error_against(r, against)
        if err is None or r.get("seconds") is None:
            continue
        out.setdefault(r["scene"], {}).setdefault(curve_label(r, against), []).append((float(r["seconds"]), float(err)))
    # points stay in sweep order (cheapest setting first): the line follows the quality knob,
    # so timing noise on a busy machine shows as a kink, not as a reordered curve
    return out


#: errors are drawn no lower than this on the log axis (an exact match would be -inf)
CHART_FLOOR = 1e-5

#: the chart's rows: (against, axis label)
CHART_ROWS = (("full", "relative RMSE vs the full solution (reference, all orders)"),
              ("own", "relative RMSE vs the method's own reference"))
#: scenes per pair of rows
CHART_COLUMNS = 4


def _noise_floors(records: list[dict], scene: str, against: str) -> dict:
    floors: dict = {}
    for r in records:
        if r["scene"] != scene or not r.get("noise_floor"):
            continue
        if against == "own" or r["reference"] == FULL_SOLUTION:
            floors[r["reference"]] = r["noise_floor"]
    return floors


def draw_chart(records: list[dict], path) -> Path:
    """Log-log error against wall seconds per frame. Per scene two panels: on top every
    method against the full solution (where one bounce is not enough, a single-scattering
    method flattens out at its bias), below each method against its own reference (single-
    scattering methods and Cycles with one bounce against single_reference). Cycles is
    dashed; the references' noise floors are dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = {against: curves(records, against) for against, _ in CHART_ROWS}
    scenes = sorted(set(data["full"]) | set(data["own"])) or ["(no records)"]
    cols = min(CHART_COLUMNS, len(scenes))
    groups = math.ceil(len(scenes) / cols)
    fig, axes = plt.subplots(2 * groups, cols, figsize=(5.2 * cols, 3.9 * 2 * groups), squeeze=False)
    for i, scene in enumerate(scenes):
        g, c = divmod(i, cols)
        for row, (against, ylabel) in enumerate(CHART_ROWS):
            ax = axes[2 * g + row][c]
            for label, pts in sorted(data[against].get(scene, {}).items()):
                x = [p[0] for p in pts]
                y = [max(p[1], CHART_FLOOR) for p in pts]
                style = "--" if label.startswith("peer: ") else "-"
                ax.plot(x, y, style, marker="o", ms=3, label=label)
            for ref, fl in sorted(_noise_floors(records, scene, against).items()):
                ax.axhline(max(fl, CHART_FLOOR), ls=":", lw=1, color="grey")
                ax.annotate(f"{ref} noise", (0.01, max(fl, CHART_FLOOR)), xycoords=("axes fraction", "data"),
                            fontsize=6, color="grey", va="bottom")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{scene}: {'all orders' if against == 'full' else 'own reference'}", fontsize=9)
            ax.set_xlabel("seconds per frame (wall, after warm-up)", fontsize=8)
            ax.set_ylabel(ylabel, fontsize=7)
            ax.grid(True, which="both", alpha=0.3)
            if data[against].get(scene):
                ax.legend(fontsize=6)
    for i in range(len(scenes), groups * cols):
        g, c = divmod(i, cols)
        axes[2 * g][c].axis("off")
        axes[2 * g + 1][c].axis("off")
    fig.suptitle("Error against time (lower left is better): top, against the full solution; "
                 "bottom, against each method's own reference")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt(v, spec="{:.3g}"):
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return spec.format(v)


#: what the report says of each file merged by ``bench --from``
SOURCE_KEYS = ("width", "scenes", "load average (start, end)", "total_seconds", "gpu")


def merge_documents(docs: list[dict], names: list[str] | None = None) -> dict:
    """One benchmark document from several (``cli.py bench --from``), in order: the records
    of a later document replace every record of the same scene x method in the earlier ones
    (Cycles rows are method ``cycles``); an equal-error study is kept whole (its speed-ups are
    against its own run's Cycles timings), a later one replacing an earlier study of the same
    scene whose methods it all covers; sky studies by name, later ones replacing; notes
    concatenated; meta lists each source's meta under ``sources``."""
    names = list(names) if names is not None else [f"document {i + 1}" for i in range(len(docs))]
    if len(names) != len(docs):
        raise ValueError("merge_documents: one name per document")
    records: list[dict] = []
    studies: list[dict] = []
    notes: list[str] = []
    sky: dict = {}
    sources = []
    for doc, name in zip(docs, names):
        if not isinstance(doc, dict) or not isinstance(doc.get("records", []), list):
            raise ValueError(f"{name}: not a benchmark JSON document (no list of records)")  # noqa: TRY004 (bad file, not a bad argument type)
        new = doc.get("records", [])
        for r in new:
            if "scene" not in r or "method" not in r:
                raise ValueError(f"{name}: a record without scene and method")
        replaced = {(r["scene"], r["method"]) for r in new}
        records = [r for r in records if (r["scene"], r["method"]) not in replaced] + list(new)
        for st in doc.get("equal_error", []):
            covered = {(m["method"], m.get("light_transmittance", "-")) for m in st.get("methods", [])}
            studies = [old for old in studies if not (
                old["scene"] == st["scene"] and {(m["method"], m.get("light_transmittance", "-"))
                                                 for m in old.get("methods", [])} <= covered)]
            studies.append({**st, "source": name})
        notes += [f"{name}: {n}" for n in doc.get("notes", [])]
        sky.update(doc.get("sky", {}) or {})
        sources.append({"file": name, **{k: v for k, v in (doc.get("meta") or {}).items() if k != "sources"}})
    return {"meta": {"sources": sources}, "records": records, "notes": notes, "equal_error": studies, "sky": sky}


def report_text(records: list[dict], notes: list[str], meta: dict) -> str:
    """A Markdown report: how to read it, the setting, one table per scene, notes."""
    lines = ["# Benchmark: error against time", "",
             ("Each row is one scene x method x quality setting, rendered at the size below. "
             "`seconds` is the median wall time of a frame after a warm-up run (GPU times include "
             "the readback); `one-time` is what the first run cost on top (shader compiles, tables). "
             "Errors are against the method's reference over the pixels the medium covers: "
             "`rel RMSE` (scored: never below the reference's own noise floor), `p95` relative "
             "error, `bias` of the mean luminance, `FLIP` = mean HDR-FLIP. A single-scattering "
             "method is measured against `single_reference`; `vs all orders` is every method's error "
             "against the full solution (the multiple-scattering `reference`), which shows where one "
             "bounce is not enough. The chart draws that on top and the own-reference error below; "
             "Cycles runs twice, with all bounces and with one volume bounce (`single`). "
             "Lower left is better."), ""]
    for k, v in meta.items():
        if k == "sources" and isinstance(v, list):  # bench --from: one line per merged file
            lines.append("- merged from (`cli.py bench --from`, later files replacing a scene x method):")
            lines += [f"  - `{src.get('file')}`: " + ", ".join(f"{a}: {b}" for a, b in src.items()
                                                              if a in SOURCE_KEYS) for src in v]
            continue
        lines.append(f"- {k}: {v}")
    lines.append("")
    by_scene: dict = {}
    for r in records:
        by_scene.setdefault(r["scene"], []).append(r)
    for scene, rows in by_scene.items():
        lines += [f"## {scene}", "",
                  "| method | device | params | seconds | one-time | rel RMSE | p95 | bias | FLIP | reference (noise floor) | vs all orders |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            params = ", ".join(f"{k}={v}" for k, v in r["params"].items())
            lines.append(
                f"| {'peer: ' if r.get('peer') else ''}{r['method']} | {r['device']} | {params} | "
                f"{_fmt(r['seconds'])} | {_fmt(r.get('one_time_seconds'))}"
                f"{' (' + str(r['shaders_compiled']) + ' shaders)' if r.get('shaders_compiled') else ''} | "
                f"{_fmt(r.get('rel_rmse_scored'))} | {_fmt(r.get('p95'))} | {_fmt(r.get('bias'), '{:+.3g}')} | "
                f"{_fmt(r.get('flip'))} | {r['reference']} ({_fmt(r.get('noise_floor'))}) | "
                f"{_fmt(error_against(r, 'full'))} |")
        lines.append("")
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- reference cost


#: the total spp (both seeds) a capped stochastic reference may take: powers of two, so runs
#: on one machine find the same capped entry in the cache
CAPPED_SPP = tuple(2 ** k for k in range(8, 14))  # 256 .. 8192


@dataclass
class ReferencePlan:
    """What a stochastic reference is predicted to cost, from two short probes (core of
    ``commands/bench.py`` reference_plan): seconds = 2 seeds x (fixed + per_spp x spp_per_seed)."""

    spp: int  # total spp (both seeds) it will run at most
    seconds: float  # predicted wall time of both seeds
    floor: float  # predicted noise floor (relative RMSE of the two-seed mean)
    capped: bool  # spp lowered below what the noise target needs, to fit the time cap
    fixed_seconds: float
    per_spp_seconds: float
    uncapped_seconds: float  # what the quality's spp / noise target was predicted to take


def plan_stochastic(probe: tuple, noise: float, spp: int, target_noise: float, min_spp: int,
                    spp_per_pass: int, cap_seconds: float | None) -> ReferencePlan:
    """Predict a two-seed stochastic reference from ``probe`` = ((spp_a, seconds_a), (spp_b,
    seconds_b)), two one-seed renders without a noise target, and ``noise``, the relative
    noise of the spp_b render. Noise falls as 1/sqrt(spp); each seed runs to spp / 2 or until
    its noise is below target_noise * sqrt(2) (compare.reference_image), in passes of
    spp_per_pass, at least min_spp. When the prediction exceeds cap_seconds, the total spp is
    lowered to the largest of CAPPED_SPP that fits (the smallest when none does): the noise
    floor it reaches is then above the target, and said (ReferencePlan.floor)."""
    (sa, ta), (sb, tb) = probe
    per_spp = max((tb - ta) / max(sb - sa, 1), 1e-9)
    fixed = max(0.0, ta - per_spp * sa)

    def seed_spp(total: int) -> int:
        most = max(2, total // 2)
        if target_noise > 0 and noise > 0:
            need = sb * (noise / (target_noise * math.sqrt(2.0))) ** 2
            need = max(float(min_spp), math.ceil(need / spp_per_pass) * spp_per_pass)
            return int(min(most, need))
        return most

    def cost(total: int) -> float:
        return 2.0 * (fixed + per_spp * seed_spp(total))

    def floor(total: int) -> float:
        return noise * math.sqrt(sb / seed_spp(total)) / math.sqrt(2.0)

    total, capped = int(spp), False
    uncapped = cost(total)
    if cap_seconds is not None and cost(total) > cap_seconds:
        fits = [s for s in CAPPED_SPP if s < total and cost(s) <= cap_seconds]
        total, capped = (max(fits) if fits else min(CAPPED_SPP)), True
    return ReferencePlan(total, cost(total), floor(total), capped, fixed, per_spp, uncapped)



def store_estimate(key: str, seconds: float, describe: dict) -> Path:
    """Remember a reference's predicted time (``<key>.estimate.json`` beside the references), so
    a later run decides whether to compute it without probing again."""
    d = reference_dir()
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{key}.estimate.json"
    path.write_text(json.dumps({**describe, "predicted_seconds": float(seconds)}, indent=1, default=float))
    return path


def load_estimate(key: str) -> dict | None:
    """The stored prediction of store_estimate, or None."""
    path = reference_dir() / f"{key}.estimate.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
