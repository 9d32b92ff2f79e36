"""Illumination networks (Szirmay-Kalos, Sbert, Umenhoffer 2005): light transport between
particles (core/numerics/particle_fit.py) along D fixed directions.

Directions: the Fibonacci sphere, d_k = (sqrt(1 - z_k^2) cos phi_k, sqrt(1 - z_k^2) sin phi_k,
z_k), z_k = 1 - (2k + 1) / D, phi_k = k pi (3 - sqrt(5)) (the golden angle), each standing for
the solid angle dw = 4 pi / D.

The network (``build``): for each direction d a line bundle: parallel lines along d on a
square lattice of spacing s (the particles' spacing h) in the plane perpendicular to d,
turned by a seeded random angle and shifted by a seeded random offset; each particle lies on
the line nearest to it, and its neighbours along d are the particles before and after it on
that line (ordered by x . d). ``prev[i, d]`` is the particle light travelling along d
reaches i from (-1: none, light enters from outside), ``has_next[i, d]`` whether light leaving
i along d reaches another particle (else it escapes the cloud). A particle's opacity for a
line of cross-section A = s^2 is a_i = 1 - exp(-m_i / A) (m_i its extinction cross-section),
so the product of (1 - a) over a line is exp(-optical depth of the line); the empty space
between particles transmits everything (T = 1: all extinction is in the particles).

The transfer, with I(i, d) the radiance reaching particle i along direction d (in its line):

    Q(i, d)     = a_i albedo_i [ sum_d' P(d', d) I(i, d') dw + sum_l S_il w_il(d) ]
    I_out(i, d) = (1 - a_i) I(i, d) + Q(i, d)
    I(i, d)     = I_out(prev(i, d), d)                           (0 without prev)

P is the discrete HG matrix normalised per column, P(d', d) = p(d' . d) / sum_d p(d' . d) dw,
so that sum_d P(d', d) dw = 1 for every d' (every scattered watt goes somewhere); what it
keeps of g is g_D = mean_d' sum_d P(d', d) (d' . d) dw (``effective_g``); ``build`` takes P of
HG g' (``matched_g``, g' < g) so that g_D = g (``phase_fit="none"``: of g itself). The direct light is
the irradiance S_il = E_l T_il of light l at particle i (T_il its transmittance to the light)
scattered into d with the column w_il(d) = p(w_l . d) / sum_d p(w_l . d) dw of the light's
exact direction w_l.

The iteration (``iterate``): source iteration with the transport along each line solved by
pointer jumping. Given I^k, Q^k follows; the new I solves x_i = (1 - a_p) x_p + Q^k(p) along
the line (p = prev(i)). Writing x_i = C_i x_ptr(i) + B_i (start: C = 1 - a_p, B = Q(p),
ptr = p), a jump composes each link with the one it points to (B += C B[ptr], C *= C[ptr],
ptr = ptr[ptr]); after J jumps x_i = C_i I^k(ptr_i) + B_i. J = 0 is the plain Jacobi hop of
the paper (light moves one particle per iteration); J >= log2(longest line) solves the
line exactly ("sweep": one scattering order per iteration). The GPU (gpu_shaders/illumnet.py) runs the
same passes on one texel per (particle, direction).

Energy (``energy``), in watts with the lines' cross-section A: injected = A sum_i a_i S_i,
absorbed = A sum_i a_i (1 - albedo_i) (sum_d I(i, d) dw + S_i), escaped = A dw sum over
(i, d) without a next particle of I_out(i, d). At the fixed point injected = absorbed +
escaped exactly (tests/test_illumnet.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .phase import henyey_greenstein

#: cells of N x D above which the network is refused before it is allocated
MAX_ENTRIES = 50_000 * 256


def fibonacci_directions(n: int) -> np.ndarray:
    """The D unit directions of the module docstring (D, 3)."""
    n = int(n)
    if n < 1:
        raise InputError(f"illumnet: directions takes at least 1, got {n}")
    k = np.arange(n)
    z = 1.0 - (2.0 * k + 1.0) / n
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to unit d and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(d, a)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def bundle_lines(position: np.ndarray, d: np.ndarray, spacing: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """(order, line start flags): the particles sorted by (line, position along d), and
    for each sorted entry whether it is the first of its line (the bundle of the module
    docstring, its turn and offset drawn from ``rng``)."""
    u, v = frame(d)
    ang = rng.uniform(0.0, 2.0 * math.pi)
    u, v = math.cos(ang) * u + math.sin(ang) * v, -math.sin(ang) * u + math.cos(ang) * v
    off = rng.uniform(0.0, 1.0, 2)
    ku = np.floor(position @ u / spacing + off[0]).astype(np.int64)
    kv = np.floor(position @ v / spacing + off[1]).astype(np.int64)
    t = position @ d
    order = np.lexsort((t, kv, ku))
    first = np.ones(len(order), bool)
    if len(order) > 1:
        first[1:] = (ku[order][1:] != ku[order][:-1]) | (kv[order][1:] != kv[order][:-1])
    return order, first


def phase_matrix(directions: np.ndarray, g: float) -> np.ndarray:
    """P (D, D), P[d', d] = p(d' . d) normalised per row d' so sum_d P[d', d] dw = 1."""
    dw = 4.0 * math.pi / len(directions)
    p = henyey_greenstein(np.clip(directions @ directions.T, -1.0, 1.0), g)
    return p / (p.sum(axis=1, keepdims=True) * dw)


def phase_column(directions: np.ndarray, w: np.ndarray, g: float) -> np.ndarray:
    """(n, D) w(d) for incident travel directions w (n, 3): p(w . d) normalised to sum dw = 1."""
    dw = 4.0 * math.pi / len(directions)
    p = henyey_greenstein(np.clip(np.atleast_2d(w) @ directions.T, -1.0, 1.0), g)
    return p / (p.sum(axis=1, keepdims=True) * dw)


def effective_g(directions: np.ndarray, P: np.ndarray) -> float:
    """The mean cosine the discrete phase matrix keeps (g_D of the module docstring)."""
    dw = 4.0 * math.pi / len(directions)
    return float(np.mean(np.sum(P * (directions @ directions.T), axis=1) * dw))


def matched_g(directions: np.ndarray, g: float, steps: int = 40) -> float:
    """The HG g' whose normalised discrete matrix keeps the mean cosine g (``phase_fit=
    mean_cosine``): bisection on g' between 0 and g (g_D grows with g' and g_D(g) > g, since the
    normalised self-direction term over-keeps a forward lobe). Where even g' = 0 keeps more
    than g (too few directions) it returns 0; g <= 0 is returned unchanged."""
    g = float(g)
    if g <= 0.0 or len(directions) < 2:
        return g
    lo, hi = 0.0, g
    if effective_g(directions, phase_matrix(directions, lo)) >= g:
        return 0.0
    if effective_g(directions, phase_matrix(directions, hi)) <= g:
        return g
    for _ in range(int(steps)):
        mid = 0.5 * (lo + hi)
        if effective_g(directions, phase_matrix(directions, mid)) < g:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Network:
    """The links of the module docstring: directions (D, 3), prev (N, D) int64 (-1: none),
    has_next (N, D) bool, a (N,) line opacity, area A (m^2), P (D, D), jumps for an exact
    sweep (ceil log2 of the longest line)."""

    directions: np.ndarray
    prev: np.ndarray
    has_next: np.ndarray
    a: np.ndarray
    area: float
    P: np.ndarray
    longest_line: int
    g: float
    g_matrix: float = math.nan

    @property
    def n(self) -> int:
        return self.prev.shape[0]

    @property
    def d(self) -> int:
        return self.prev.shape[1]

    @property
    def dw(self) -> float:
        return 4.0 * math.pi / self.d

    @property
    def sweep_jumps(self) -> int:
        return max(0, math.ceil(math.log2(max(self.longest_line, 1))))


def build(particles, directions: int, seed: int = 0, phase_fit: str = "mean_cosine") -> Network:
    """The network over ``particles`` (particle_fit.Particles) for D Fibonacci directions; its
    phase matrix from HG g (``phase_fit="none"``) or from ``matched_g`` (``"mean_cosine"``)."""
    if phase_fit not in ("none", "mean_cosine"):
        raise InputError(f"illumnet: phase_fit must be 'none' or 'mean_cosine', got {phase_fit!r}")
    n, dcount = len(particles), int(directions)
    if n * dcount > MAX_ENTRIES:
        raise InputError(f"illumnet: {n} particles x {dcount} directions is over {MAX_ENTRIES} network entries")
    dirs = fibonacci_directions(dcount)
    rng = np.random.default_rng(seed)
    prev = np.full((n, dcount), -1, np.int64)
    has_next = np.zeros((n, dcount), bool)
    s = max(float(particles.spacing), 1e-9)
    longest = 1 if n else 0
    for k in range(dcount):
        order, first = bundle_lines(particles.position, dirs[k], s, rng)
        if n == 0:
            continue
        p = np.where(first, -1, np.r_[-1, order[:-1]])
        prev[order, k] = p
        has_next[order[:-1][~first[1:]], k] = True
        starts = np.flatnonzero(first)
        longest = max(longest, int(np.max(np.diff(np.r_[starts, n]))))
    area = s * s
    a = -np.expm1(-np.asarray(particles.mass, float) / area)
    g_m = matched_g(dirs, particles.g) if phase_fit == "mean_cosine" else float(particles.g)
    return Network(dirs, prev, has_next, a, area, phase_matrix(dirs, g_m), longest, float(particles.g), g_m)


def sun_transmittance(particles, net: Network, travel: np.ndarray, seed: int = 0) -> np.ndarray:
    """(N,) transmittance from outside the cloud to each particle along the light's travel
    direction: the product of (1 - a) of the particles before it on its line of a bundle
    along ``travel`` (the network's line model; the particle itself not included)."""
    n = len(particles)
    if n == 0:
        return np.zeros(0)
    order, first = bundle_lines(particles.position, np.asarray(travel, float), net.area ** 0.5,
                                np.random.default_rng(seed + 7_777_777))
    tau = np.asarray(particles.mass, float)[order] / net.area
    c = np.cumsum(tau)
    start = np.maximum.accumulate(np.where(first, np.arange(n), 0))
    before = c - tau - (c[start] - tau[start])
    out = np.empty(n)
    out[order] = np.exp(-before)
    return out


def direct_source(net: Network, particles, light_terms) -> tuple[np.ndarray, np.ndarray]:
    """(Q_direct (N, D, 3), S (N, 3) the total irradiance reaching each particle) from
    light_terms [(travel directions (N, 3), irradiance S_il (N, 3)), ...]."""
    q = np.zeros((net.n, net.d, 3))
    s_total = np.zeros((net.n, 3))
    for travel, s in light_terms:
        w = phase_column(net.directions, travel, net.g if math.isnan(net.g_matrix) else net.g_matrix)
        if w.shape[0] == 1:
            w = np.broadcast_to(w, (net.n, net.d))
        q += w[:, :, None] * s[:, None, :]
        s_total += s
    q *= (net.a[:, None] * particles.albedo)[:, None, :]
    return q, s_total


def scatter(net: Network, albedo: np.ndarray, I: np.ndarray, q_direct: np.ndarray) -> np.ndarray:
    """Q (N, D, 3) of the module docstring from I (N, D, 3)."""
    s = np.matmul(np.ascontiguousarray(I.transpose(0, 2, 1)), net.P * net.dw).transpose(0, 2, 1)
    return s * (net.a[:, None] * albedo)[:, None, :] + q_direct


def step(net: Network, albedo, I, q_direct, jumps: int) -> np.ndarray:
    """One iteration of the module docstring: I^k (N, D, 3) -> I^(k+1). Entries are
    flattened to i D + d, with D more entries for the sentinel particle n (C = 0, B = 0,
    x = 0, pointing to itself)."""
    n, dcount = net.n, net.d
    q = scatter(net, albedo, I, q_direct)
    col = np.arange(dcount)
    none = net.prev < 0
    base = np.where(none, n, net.prev) * dcount + col  # flat entry of (ptr, d)
    ptr = np.concatenate([base.ravel(), n * dcount + col])
    a_ext = np.r_[net.a, 0.0]
    C = np.where(none, 0.0, 1.0 - a_ext[np.where(none, n, net.prev)]).ravel()
    C = np.r_[C, np.zeros(dcount)]
    flat_q = np.concatenate([q.reshape(-1, 3), np.zeros((dcount, 3))])
    B = flat_q[ptr]
    for _ in range(int(jumps)):
        B += C[:, None] * B[ptr]
        C = C * C[ptr]
        ptr = ptr[ptr]
    flat_i = np.concatenate([I.reshape(-1, 3), np.zeros((dcount, 3))])
    x = B + C[:, None] * flat_i[ptr]
    return x[:-dcount].reshape(n, dcount, 3)


@dataclass
class Solution:
    """I (N, D, 3); iterations run; the relative change of the last check; history of
    (iteration, relative change) per check."""

    I: np.ndarray
    iterations: int
    change: float
    history: list


def relative_change(new: np.ndarray, old: np.ndarray) -> float:
    total = float(np.sum(np.abs(new)))
    return float(np.sum(np.abs(new - old))) / total if total > 0 else 0.0


def iterate(net: Network, albedo, q_direct, max_iterations: int, tolerance: float, jumps: int,
            start=None, check_every: int = 4, stepper=None, extrapolate: bool = False) -> Solution:
    """Iterate from ``start`` (or 0) in blocks of ``check_every`` steps until the relative
    change between two block ends is under ``tolerance`` or ``max_iterations`` steps ran.
    ``stepper(I, steps) -> I`` runs a block (default: ``step`` in numpy; the GPU passes
    its own, with the same checks).

    ``extrapolate``: the iteration is linear with a positive operator, so its error ends up
    along the dominant eigenvector, shrinking by rho per step (Perron-Frobenius); with r =
    rho^k measured as the ratio of two successive block changes (|d_j| / |d_(j-1)|, agreeing
    within 10% with the ratio before), the limit is I + d_j r / (1 - r) (Lyusternik's
    extrapolation), taken at most every other block, clipped at 0."""
    I = np.zeros((net.n, net.d, 3)) if start is None else np.array(start, float)
    if stepper is None:
        def stepper(x, k):
            for _ in range(k):
                x = step(net, albedo, x, q_direct, jumps)
            return x
    done, change, history = 0, math.inf, []
    norms, jumped = [], True
    while done < max_iterations:
        k = min(check_every, max_iterations - done)
        new = stepper(I, k)
        done += k
        change = relative_change(new, I)
        history.append((done, change))
        d = new - I
        I = new
        if change < tolerance:
            break
        norms.append(float(np.sum(np.abs(d))) if k == check_every else math.nan)
        if extrapolate and not jumped and len(norms) >= 3 and norms[-2] > 0 and norms[-3] > 0:
            r, r_before = norms[-1] / norms[-2], norms[-2] / norms[-3]
            if 0.0 < r < 0.98 and abs(r - r_before) < 0.1 * r:
                I = np.maximum(I + d * (r / (1.0 - r)), 0.0)
                history.append((done, "extrapolated", r))
                jumped = True
                continue
        jumped = False
    return Solution(I, done, change, history)


def energy(net: Network, particles, I, q_direct, s_total) -> dict:
    """Watts (3,) injected, absorbed, escaped for the solution I (module docstring)."""
    a, alb, A, dw = net.a, particles.albedo, net.area, net.dw
    q = scatter(net, alb, I, q_direct)
    out = (1.0 - a)[:, None, None] * I + q
    injected = A * np.sum(a[:, None] * s_total, axis=0)
    absorbed = A * np.sum((a[:, None] * (1.0 - alb)) * (I.sum(axis=1) * dw + s_total), axis=0)
    escaped = A * dw * np.sum(out * (~net.has_next)[..., None], axis=(0, 1))
    return {"injected": injected, "absorbed": absorbed, "escaped": escaped}


def interpolation_weights(directions: np.ndarray, w: np.ndarray, k: int = 4):
    """(indices (n, k), weights (n, k)) interpolating a function on the directions at unit
    vectors w (n, 3): the k nearest directions weighted by (cos - cos of the (k+1)-th nearest)
    / (1 - cos + 1e-9), normalised: continuous in w (a weight vanishes as its direction
    leaves the set) and exact on a direction (its weight dominates)."""
    c = np.atleast_2d(w) @ directions.T
    k = min(k, directions.shape[0])
    if k == directions.shape[0]:
        idx = np.argsort(-c, axis=1)
        wts = np.ones(idx.shape)
        return idx, wts / wts.sum(axis=1, keepdims=True)
    part = np.argpartition(-c, k, axis=1)[:, : k + 1]
    cp = np.take_along_axis(c, part, axis=1)
    srt = np.argsort(-cp, axis=1)
    part, cp = np.take_along_axis(part, srt, axis=1), np.take_along_axis(cp, srt, axis=1)
    wts = (cp[:, :k] - cp[:, k:k + 1] + 1e-12) / (1.0 - cp[:, :k] + 1e-9)
    return part[:, :k], wts / wts.sum(axis=1, keepdims=True)
