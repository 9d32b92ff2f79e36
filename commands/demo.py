"""``cli.py demo``: the gallery of the built-in scenes (the project's main job).

Renders each built-in scene with the methods made for it (``GALLERY``; every method appears
at least once, ``raymarch`` beside them as the common baseline; ``--methods`` renders the
given methods on every scene instead), writes scene-linear EXRs, PNG previews
(display-referred: exposure-normalised, sRGB-encoded, for looking only), a contact sheet and
a Markdown index with devices, timings and warnings.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

from ..core import methods
from ..core.errors import InputError, MethodRangeError
from ..core.model import builtin_scenes

#: scene -> the methods the gallery shows on it, the ones made for it: fog with point lights,
#: analytic (street's glow on the wall and ground too); the plumes and the cloud, raymarch
#: (the common baseline), slicing, billboards, VPLs for the smoke's multiple scattering,
#: half-angle slicing, Wang's billboard clouds and illumination networks for the cloud's;
#: occluders, the shadow-map family (raymarch ignores mesh shadows on light rays, so it is not
#: shown there), LPV (the bounce off the ground; LPV in the room costs a minute of CPU at 512
#: pixels wide) and auto's choice (on the shafts at 5% nothing is predicted to meet the budget and
#: the closest, LPV or the shadow map within a few per cent of each other, is said and rendered).
#: Every image method appears at least once, by name or as auto's choice (tests/test_demo.py).
GALLERY = {
    "fog_point": ("analytic",),
    "smoke": ("raymarch", "absorption", "slicing", "billboards", "vpl"),
    "shafts": ("shadowmap", "lpv", "auto"),
    "cloud": ("halfangle", "wang", "raymarch", "illumnet"),
    "smoke_occluded": ("dsm", "tfm"),
    "street": ("analytic",),
    "smoke_detail": ("raymarch",),
    "room": ("shadowmap",),
}
#: (scene, method) -> the gallery's parameters where they are not the method's defaults, said
#: in the index and under the image: vpl's gather costs about 1024 VPLs x 16 steps a pixel, so
#: the gallery gathers at a quarter of the resolution (6.7 s on smoke at 512 px, load 2; at full
#: resolution, minutes). VPLs are shown on the dense smoke, where they are accurate (a few % from
#: the path tracer); on the cloud (albedo 0.99, g 0.8) they are 40-190% off and illumnet is shown.
GALLERY_PARAMS = {("smoke", "vpl"): {"indirect_scale": 4}}


def add_parser(sub):
    p = sub.add_parser("demo", help="render the demo gallery of the built-in scenes")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--scenes", nargs="+", default=list(builtin_scenes.BUILTIN))
    p.add_argument("--methods", nargs="+",
                   help="methods to run on every scene (default: the gallery's methods made for each scene)")
    p.add_argument("--size", type=int, default=512, help="image width in pixels (height follows the scene)")
    p.add_argument("--device", choices=["gpu", "cpu", "auto"], default="auto")
    p.add_argument("--skies", nargs="*", default=["preetham", "precomputed"],
                   help="sky methods to add (default both; none to skip)")
    p.add_argument("--compare", action="store_true",
                   help="measure each method against its reference (computed once, then cached)")
    p.add_argument("--compare-quality", choices=["quick", "standard"], default="quick",
                   help="quality of the references the errors are measured against (default quick: the path "
                        "tracer at 256 spp or 5%% noise, its noise floor stated beside each error; standard is the "
                        "benchmark's 8192 spp or 2%%, minutes per scene on a dense cloud)")
    p.add_argument("--compare-size", type=int, default=32,
                   help="image width at which the errors are measured (default 32: the converged references "
                        "with mesh shadows and surface scattering take minutes at the gallery's size)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON line (the rows, the index) instead of the table; progress goes to stderr")
    p.set_defaults(func=run)


def preview_scale(image: np.ndarray) -> float:
    """The exposure of a preview: the 99.5th percentile of the radiance."""
    return float(np.percentile(np.nan_to_num(image[..., :3].astype(np.float64)), 99.5))


def preview_png(image: np.ndarray, path: Path, scale: float | None = None) -> np.ndarray:
    """A display-referred PNG of a scene-linear image: scaled so ``scale`` (default: the
    99.5th percentile of the radiance) maps to 1, then sRGB-encoded. Returns the PNG's
    (h, w, 3) uint8 pixels."""
    from ..operators.image_io import _oiio

    rgb = np.nan_to_num(image[..., :3].astype(np.float64))
    scale = preview_scale(image) if scale is None else scale
    rgb = np.clip(rgb / scale if scale > 0 else rgb, 0.0, 1.0)
    srgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * rgb ** (1 / 2.4) - 0.055)
    oiio = _oiio()
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(image.shape[1], image.shape[0], 3, oiio.UINT8)
    out.open(str(path), spec)
    pixels = (srgb * 255 + 0.5).astype(np.uint8)
    out.write_image(pixels)
    out.close()
    return pixels


def contact_sheet(rows: list[dict], previews: dict, path: Path) -> Path:
    """One PNG of the whole gallery: a row per scene, a column per method, under each
    image its method, device, seconds and error (``rows`` as in demo.json, ``previews``
    {png name: uint8 pixels}); skipped cells say why in one line."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    cols = max(sum(1 for r in rows if r["scene"] == s) for s in scenes)
    fig, axes = plt.subplots(len(scenes), cols, figsize=(2.4 * cols, 2.5 * len(scenes)), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for i, scene in enumerate(scenes):
        for j, r in enumerate(r for r in rows if r["scene"] == scene):
            ax = axes[i][j]
            if "skipped" in r:
                ax.text(0.5, 0.5, "\n".join(textwrap.wrap(f"{r['method']}: skipped: {r['skipped']}", 34)[:6]),
                        ha="center", va="center", fontsize=5, transform=ax.transAxes)
                continue
            ax.imshow(previews[r["png"]])
            error = r.get("error", "-").replace(" rel. RMSE vs ", " vs ")
            name = r["method"] if r.get("requested", r["method"]) == r["method"] else f"{r['requested']} -> {r['method']}"
            name = _label(name, r.get("gallery_params", {}))
            ax.set_title(f"{name} ({r['device']}) {r['seconds']:.2f} s\n{error}", fontsize=6)
        axes[i][0].text(-0.06, 0.5, scene, rotation=90, ha="right", va="center", fontsize=8,
                        transform=axes[i][0].transAxes)
    title = "Participating Media gallery: method (device), seconds per frame, error against its reference"
    fig.suptitle("\n".join(textwrap.wrap(title, max(40, 30 * cols))), fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / (2.5 * len(scenes))))  # room for the title
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def gallery_methods(scene_name: str) -> tuple[str, ...]:
    """The methods the gallery shows on a scene (raymarch on a scene it does not list)."""
    return GALLERY.get(scene_name, ("raymarch",))


def gallery_params(scene_name: str, method: str, args) -> dict:
    """The parameters a cell renders with: the method's defaults but GALLERY_PARAMS (not
    applied with --methods, which renders the defaults)."""
    return {} if args.methods else dict(GALLERY_PARAMS.get((scene_name, method), {}))


def _label(method: str, params: dict) -> str:
    return method + (f" ({', '.join(f'{k}={v}' for k, v in params.items())})" if params else "")


def missing_from_gallery() -> list[str]:
    """Image methods (ground truths aside) that no gallery scene shows, by name or as the
    method a chooser (auto) picks there."""
    from ..operators import pipeline

    pipeline.load_blender_methods()
    shown = {m for ms in GALLERY.values() for m in ms}
    for scene_name, names in GALLERY.items():
        for name in names:
            if methods.get(name).choose is not None:
                scene = builtin_scenes.build(scene_name, width=16)
                shown.add(pipeline.resolve(scene, name, GALLERY_PARAMS.get((scene_name, name), {}))[0].name)
    return [m for m in methods.rendering_methods("image") if m not in shown]


def measured_error(scene_name: str, method: str, args, params: dict | None = None) -> dict:
    """The method's error against its reference, both rendered at ``--compare-size`` pixels
    wide (the same settings as the gallery's image, a smaller camera)."""
    from ..operators import pipeline
    from ..operators.compare import compare_result

    small = builtin_scenes.build(scene_name, width=min(args.compare_size, args.size))
    return compare_result(small, pipeline.render(small, method, args.device, params), quality=args.compare_quality,
                          with_flip=False)


def _error_text(info: dict) -> str:
    if info.get("rel_rmse") is None:
        return "-"
    floor = float(info.get("noise_floor") or 0.0)
    text = f"{100 * info['rel_rmse']:.3g}% rel. RMSE vs {info['reference']}"
    if floor >= 1e-3:  # a stochastic reference's noise: errors below it are not resolved
        text += f" (noise {100 * floor:.2g}%)"
    return text


def run(args) -> int:
    from ..operators import pipeline
    from ..operators.film import make_film
    from ..operators.image_io import write_exr

    def say(text: str) -> None:  # with --json, stdout carries the JSON line only
        print(text, file=sys.stderr if args.json else sys.stdout, flush=True)

    wall0, cpu0, load0 = time.perf_counter(), _cpu_seconds(), os.getloadavg()[0]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pipeline.load_blender_methods()
    unknown = [m for m in args.methods or () if m not in methods.all_methods()]
    if unknown:
        raise InputError(f"unknown method(s) {', '.join(unknown)}; see cli.py methods")
    rows = []
    previews: dict = {}
    for scene_name in args.scenes:
        scene = builtin_scenes.build(scene_name, width=args.size)
        # one exposure per scene (its first image's), so that the methods' previews compare by
        # brightness: street's glow on the wall and the ground, which raymarch lacks
        scene_scale = None
        for method in args.methods or gallery_methods(scene_name):
            params = gallery_params(scene_name, method, args)
            cpu = _cpu_seconds()
            try:
                result = pipeline.render(scene, method, args.device, params)
            except (MethodRangeError, InputError) as exc:
                rows.append({"scene": scene_name, "method": method, "skipped": str(exc)})
                say(f"{scene_name:10s} {method:18s} skipped: {exc}")
                continue
            cpu = _cpu_seconds() - cpu
            compare_seconds = None
            if args.compare:
                t = time.perf_counter()
                result.info.update(measured_error(scene_name, method, args, params))
                compare_seconds = time.perf_counter() - t
            stem = f"{scene_name}_{method}"
            film, _ = make_film(scene, result, transparent=False)  # RGB with the world, alpha 1
            write_exr(out / f"{stem}.exr", film.image)
            scene_scale = preview_scale(result.image) if scene_scale is None else scene_scale
            previews[f"{stem}.png"] = preview_png(result.image, out / f"{stem}.png", scene_scale)
            row = {"scene": scene_name, **result.summary(), "requested": method, "exr": f"{stem}.exr",
                   "png": f"{stem}.png", "cpu_seconds": cpu}
            if params:
                row["gallery_params"] = params
            rows.append(row)
            error = _error_text(result.info)
            row["error"] = error
            if compare_seconds is not None:
                row["compare_seconds"] = compare_seconds
                row["reference_cached"] = bool(result.info.get("reference_cached"))
            say(f"{scene_name:10s} {_label(method, params):18s} {result.device:3s} {result.seconds:8.3f} s "
                f"({cpu:.1f} s CPU)  {error}"
                + (f" (measured in {compare_seconds:.1f} s)" if compare_seconds is not None else "")
                + (f"  ({'; '.join(result.warnings)})" if result.warnings else ""))
    for sky in args.skies:
        result = pipeline.render(None, sky, args.device, {"width": 2 * args.size})
        stem = f"sky_{sky}"
        write_exr(out / f"{stem}.exr", result.image)
        previews[f"{stem}.png"] = preview_png(result.image, out / f"{stem}.png")
        rows.append({"scene": "sky (elevation 15 deg)", **result.summary(), "exr": f"{stem}.exr",
                     "png": f"{stem}.png", "error": "-"})
        say(f"{'sky':10s} {sky:18s} {result.device:3s} {result.seconds:8.3f} s"
            + (f"  ({'; '.join(result.warnings)})" if result.warnings else ""))
    (out / "demo.json").write_text(json.dumps(rows, indent=1, default=float))
    sheet = contact_sheet(rows, previews, out / "contact_sheet.png")
    wall, cpu = time.perf_counter() - wall0, _cpu_seconds() - cpu0
    load = f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    timing = (f"This run: {sum('skipped' not in r for r in rows)} images in {wall:.0f} s of wall time and {cpu:.0f} s "
              f"of CPU time (this process, every thread; the machine's load average {load}).")
    lines = ["# Participating Media demo gallery", "",
             ("Scene-linear EXRs beside this file; the PNGs are display previews (sRGB, one exposure per scene: "
              "its first image's 99.5th percentile maps to white)."),
             f"The whole gallery on one page: [{sheet.name}]({sheet.name}).",
             *([("Each scene with the methods made for it, at the methods' defaults but where the method column "
                 "names a parameter (chosen to keep `make demo` within its budget).")] if not args.methods else []),
             *([(f"The errors are measured at {min(args.compare_size, args.size)} pixels wide (method and reference "
                 "with the gallery's settings on a smaller camera), so that the converged references take seconds.")]
               if args.compare else []),
             *([(f"The references are at quality '{args.compare_quality}'"
                 + (" (the path tracer at up to 256 spp or 5% noise: its noise is stated beside each error it "
                    "measured; an error near that noise is not resolved)" if args.compare_quality == "quick" else "")
                 + ".")] if args.compare else []), timing, "",
             "| scene | method | device | seconds | error vs reference | preview | notes |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "skipped" in r:
            lines.append(f"| {r['scene']} | {r['method']} | - | - | - | - | skipped: {r['skipped']} |")
        else:
            method = _label(r["method"] if r.get("requested", r["method"]) == r["method"]
                            else f"{r['requested']} -> {r['method']}", r.get("gallery_params", {}))
            lines.append(f"| {r['scene']} | {method} | {r['device']} | {r['seconds']:.3f} | {r['error']} | "
                         f"![]({r['png']}) | {'; '.join(r['warnings'])} |")
    (out / "index.md").write_text("\n".join(lines) + "\n")
    if args.json:
        print(json.dumps({"out": str(out), "index": str(out / "index.md"), "contact_sheet": str(sheet), "rows": rows},
                         default=float))
    else:
        print(f"gallery: {out / 'index.md'}")
    say(timing)
    return 0


def _cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
