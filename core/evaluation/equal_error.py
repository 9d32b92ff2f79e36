"""Equal-error speed-up: how long a method needs to reach the error a peer reaches.

Both curves are measured against ONE referee (for single scattering: Cycles with one
volume bounce at a high sample count, mean of two seeds), so any gap between the project's
conventions and Cycles' counts against the project.

A method's quality sweep gives points (seconds, error). The time it needs for a target
error e is read off that curve by log-log interpolation between the two points that
bracket e (errors are taken as non-increasing in time: each point's error is replaced by
the best error reached so far). If even the best point misses e, the target is "not
reached" and no speed-up is claimed.
"""

from __future__ import annotations

import itertools
import math


def time_to_reach(points, target: float) -> float | None:
    """Seconds a sweep needs for error <= target, or None when it never gets there.

    points: iterable of (seconds, error), any order."""
    pts = sorted((float(t), float(e)) for t, e in points if t > 0 and e > 0)
    if not pts:
        return None
    best, hull = math.inf, []
    for t, e in pts:
        best = min(best, e)
        hull.append((t, best))
    if hull[0][1] <= target:
        return hull[0][0]
    for (t0, e0), (t1, e1) in itertools.pairwise(hull):
        if e1 <= target < e0:
            # straight line in log-log between the bracketing points
            f = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0)))
    return None


def speedups(method_points, peer_points) -> list[dict]:
    """For every peer point (label, seconds, error): the method's time to the same error and
    the ratio peer seconds / method seconds (None where the method does not reach it)."""
    out = []
    for label, t_peer, e_peer in peer_points:
        t = time_to_reach(method_points, e_peer)
        out.append({"peer": label, "peer_seconds": t_peer, "peer_error": e_peer, "method_seconds": t,
                    "speedup": (t_peer / t) if t else None})
    return out


def report_rows(study: dict) -> list[str]:
    """Markdown lines for one scene's study (see commands/bench.py equal_error_study): per
    method (and light transmittance: "-" for a method without that choice), its time to each
    Cycles point's error and the speed-up; then every sweep point."""
    peers = study["peer_points"]
    lines = [(f"### {study['scene']} ({study['width']}x{study['height']}), referee: {study['referee']} "
              f"(noise floor {study['referee_floor']:.2g})"), "",
             "Cycles with one volume bounce: " + ", ".join(
                 f"{p['spp']} spp {p['seconds']:.3g} s, error {p['error']:.3g}" for p in peers) + ".", "",
             *([f"From `{study['source']}` (its own run: these Cycles times are that run's).", ""]
               if study.get("source") else []),
             "| method | light transmittance | best error | "
             + " | ".join(f"speed-up at Cycles {p['spp']} spp" for p in peers) + " |",
             "|---|---|---|" + "---|" * len(peers)]
    for row in study["methods"]:
        best = min((p["error"] for p in row["points"]), default=float("nan"))
        cells = [f"{r['speedup']:.0f}x ({r['method_seconds']:.3g} s)" if r["speedup"] else "not reached"
                 for r in row["speedups"]]
        lines.append(f"| {row['method']} | {row.get('light_transmittance', '-')} | {best:.3g} | "
                     + " | ".join(cells) + " |")
    lines += ["", "| method | params | device | s | numpy s | error vs referee |", "|---|---|---|---|---|---|"]
    for row in study["methods"]:
        for p in row["points"]:
            params = ", ".join(f"{k}={v}" for k, v in p["params"].items())
            cpu = f"{p['cpu_seconds']:.3g}" if p.get("cpu_seconds") else "-"
            lines.append(f"| {row['method']} | {params} | {p['device']} | {p['seconds']:.3g} | {cpu} | {p['error']:.3g} |")
    return lines + [""]
