"""A material's volume node graph, evaluated the way Cycles' SVM evaluates it.

``volume_coefficients(material, attributes, shape, name, warnings)`` walks the graph that
feeds the active Material Output's Volume socket and returns the scattering and absorption
coefficients (1/m, RGB) and the Henyey-Greenstein g, evaluated on numpy arrays: each
grid ``attributes[name]`` is an array of ``shape`` (the voxels of a Volume object), so a
graph of Attribute / Math / Map Range / ColorRamp / RGB nodes is baked per voxel. For a
mesh volume ``attributes`` is empty and ``shape`` is ``()``.

The closures follow Cycles (svm_node_closure_volume, svm_node_principled_volume):

- Volume Scatter: sigma_s = Color x Density (every scattered ray is also extinct).
- Volume Absorption: sigma_a = (1 - Color) x Density.
- Volume Coefficients (Blender 5): sigma_s and sigma_a are its Scatter and Absorption
  Coefficients (clamped at 0).
- Principled Volume: Density x (Density Attribute's grid, when named and present),
  Color x (Color Attribute's grid), then core/model/media.py principled_coefficients:
  sigma_s = Color D, sigma_a = (1 - Color)(1 - sqrt(Absorption Color)) D.
- Add Shader sums closures; Mix Shader weighs them by (1 - Fac) and Fac.
- Emission (W/(m^3 sr), not multiplied by any density): the Emission node's Color x
  Strength, Volume Coefficients' Emission Coefficients, Principled Volume's Emission
  Strength x Emission Color plus its blackbody, Tint x 5.670373e-8 x 1e-6 / pi x
  mix(1, T^4, Blackbody Intensity) x blackbody_rgb(T) with T = Temperature x the
  Temperature Attribute's grid (svm_node_principled_volume).
- Densities are clamped at 0 as Cycles does (fmaxf(density, 0)).

Colour to float conversions use Cycles' Rec.709 luminance (0.2126, 0.7152, 0.0722).
Volume Scatter's and Volume Coefficients' phase functions (Henyey-Greenstein, Rayleigh,
Draine, Mie, Fournier-Forand) are read into core/numerics/phase.py's.
Anything this module does not understand (a node type, a Math operation, a group, a muted node) is named in a warning with the
node's name, and the socket's own unlinked value is used in its place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Rec.709 luminance, Cycles' colour -> float conversion
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: W/(m^2 K^4), the constant of Cycles' blackbody emission (5.670373e-8)
STEFAN_BOLTZMANN = 5.670373e-8


@dataclass
class VolumeCoefficients:
    """sigma_s, sigma_a, emission: arrays (*shape, 3) in 1/m (emission W/(m^3 sr));
    g: the HG asymmetry; reads_attributes: whether any Attribute node is in the graph."""

    sigma_s: np.ndarray
    sigma_a: np.ndarray
    emission: np.ndarray
    g: float
    reads_attributes: bool
    #: a phase other than HG(g) (core/numerics/phase.py), None for HG
    phase_function: object = None


@dataclass
class _Closure:
    sigma_s: np.ndarray
    sigma_a: np.ndarray
    emission: np.ndarray
    phase: list  # (weight array, HG g or a core/numerics/phase.py phase) per scattering closure

    def scaled(self, w):
        w3 = np.asarray(w)[..., None]
        return _Closure(self.sigma_s * w3, self.sigma_a * w3, self.emission * w3,
                        [(pw * w, g) for pw, g in self.phase])

    def __add__(self, other):
        return _Closure(self.sigma_s + other.sigma_s, self.sigma_a + other.sigma_a,
                        self.emission + other.emission, self.phase + other.phase)


def volume_output_socket(material):
    """The Volume socket of the active Material Output (ALL or CYCLES target), or None."""
    if material is None or material.node_tree is None:
        return None
    outs = [n for n in material.node_tree.nodes if n.type == "OUTPUT_MATERIAL"]
    out = next((n for n in outs if n.is_active_output and n.target in ("ALL", "CYCLES")), None)
    out = out or next((n for n in outs if n.target == "CYCLES"), None)
    return None if out is None else out.inputs["Volume"]


#: Math node operations (Cycles' svm_math: division by 0 and pow of a negative base
#: by a non-integer give 0)
_MATH = {
    "ADD": lambda a, b, c: a + b, "SUBTRACT": lambda a, b, c: a - b,
    "MULTIPLY": lambda a, b, c: a * b,
    "DIVIDE": lambda a, b, c: np.divide(a, b, out=np.zeros_like(a * b), where=b != 0),
    "MULTIPLY_ADD": lambda a, b, c: a * b + c,
    "POWER": lambda a, b, c: _safe_pow(a, b),
    "MINIMUM": lambda a, b, c: np.minimum(a, b), "MAXIMUM": lambda a, b, c: np.maximum(a, b),
    "ABSOLUTE": lambda a, b, c: np.abs(a), "SQRT": lambda a, b, c: np.sqrt(np.maximum(a, 0.0)),
    "EXPONENT": lambda a, b, c: np.exp(a),
    "LESS_THAN": lambda a, b, c: (a < b).astype(float), "GREATER_THAN": lambda a, b, c: (a > b).astype(float),
    "SIGN": lambda a, b, c: np.sign(a),
}



def _safe_pow(a, b):
    """Cycles' safe_powf: a^b, 0 for a < 0 with a non-integer b."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    odd = np.where(np.mod(b, 2.0) == 1.0, -1.0, 1.0)
    return np.where(a >= 0, np.abs(a) ** b, np.where(np.floor(b) == b, odd * np.abs(a) ** b, 0.0))


class _Rgb:
    """A colour (or vector) value: an array (*shape, 3) or (3,), kept apart from floats."""

    def __init__(self, rgb):
        self.rgb = np.asarray(rgb, float)


class _Evaluator:
    def __init__(self, attributes: dict, shape, where: str, warnings: list[str]):
        self.attributes = attributes
        self.shape = tuple(shape)
        self.where = where
        self.warnings = warnings
        self.reads_attributes = False
        self._said: set = set()

    # ------------------------------------------------------------------ reporting

    def warn(self, text: str) -> None:
        if text not in self._said:
            self._said.add(text)
            self.warnings.append(f"{self.where}: {text}")

    def zeros3(self):
        return np.zeros(self.shape + (3,))

    # ------------------------------------------------------------------ links

    def _source(self, socket):
        """(node, output socket) feeding ``socket``, skipping reroutes, or None."""
        seen = 0
        while socket.is_linked and seen < 64:
            link = socket.links[0]
            if getattr(link, "is_muted", False) or not link.is_valid:
                return None
            node = link.from_node
            if node.type == "REROUTE":
                socket = node.inputs[0]
                seen += 1
                continue
            if node.mute:
                self.warn(f"node '{node.name}' is muted; the socket's own value is used")
                return None
            return node, link.from_socket
        return None

    # ------------------------------------------------------------------ values

    def value(self, socket):
        """Float (shape) or colour/vector (*shape, 3) array of an input socket."""
        src = self._source(socket)
        if src is None:
            return self._default(socket)
        node, out = src
        v = self.node_output(node, out, socket)
        return v if v is not None else self._default(socket)

    def float(self, socket):
        v = self.value(socket)
        v = v.rgb @ LUMINANCE if isinstance(v, _Rgb) else np.asarray(v, float)
        return np.broadcast_to(v, self.shape).astype(float)

    def color(self, socket):
        v = self.value(socket)
        v = v.rgb if isinstance(v, _Rgb) else np.broadcast_to(np.asarray(v, float), self.shape)[..., None] * np.ones(3)
        return np.broadcast_to(v, self.shape + (3,)).astype(float)

    @staticmethod
    def _default(socket):
        dv = getattr(socket, "default_value", 0.0)
        try:
            seq = list(dv)
        except TypeError:
            return float(dv)
        return _Rgb(np.array(seq[:3], float))

    def node_output(self, node, out, consumer):
        kind = node.type
        if kind == "VALUE":
            return float(node.outputs[0].default_value)
        if kind == "RGB":
            return _Rgb(np.array(node.outputs[0].default_value[:3], float))
        if kind == "ATTRIBUTE":
            return self._attribute(node, out)
        if kind == "MATH":
            return self._math(node)
        if kind == "MAP_RANGE":
            return self._map_range(node)
        if kind == "CLAMP":
            x, lo, hi = (self.float(node.inputs[n]) for n in ("Value", "Min", "Max"))
            if node.clamp_type == "RANGE":
                lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
            return np.minimum(np.maximum(x, lo), hi)
        if kind == "VALTORGB":
            return self._color_ramp(node, out)
        if kind in ("MIX", "MIX_RGB"):
            return self._mix(node)
        if kind == "BLACKBODY":
            from .blender_units import blackbody_rgb

            return _Rgb(blackbody_rgb(self.float(node.inputs["Temperature"])))
        self.warn(f"node '{node.name}' ({node.bl_idname}) is not understood; "
                  f"'{consumer.name}' takes its own value instead")
        return None

    def _attribute(self, node, out):
        self.reads_attributes = True
        if node.attribute_type != "GEOMETRY":
            self.warn(f"Attribute node '{node.name}' reads a {node.attribute_type.lower()} attribute; read as 0")
            return 0.0
        name = node.attribute_name
        grid = self.attributes.get(name)
        if grid is None:
            self.warn(f"Attribute node '{node.name}': no float grid named '{name}' here; read as 0 "
                      f"(grids: {', '.join(sorted(self.attributes)) or 'none'})")
            return 0.0
        if out.name == "Alpha":
            self.warn(f"Attribute node '{node.name}': the Alpha output is read as 1")
            return 1.0
        if out.name in ("Color", "Vector"):
            return _Rgb(np.asarray(grid, float)[..., None] * np.ones(3))
        return np.asarray(grid, float)

    def _math(self, node):
        op = _MATH.get(node.operation)
        if op is None:
            self.warn(f"Math node '{node.name}': operation {node.operation} is not understood; "
                      "its first input is passed through")
            return self.float(node.inputs[0])
        a, b, c = (self.float(node.inputs[i]) for i in range(3))
        with np.errstate(all="ignore"):
            r = np.asarray(op(a, b, c), float)
        r = np.where(np.isfinite(r), r, 0.0)
        return np.clip(r, 0.0, 1.0) if node.use_clamp else r

    def _map_range(self, node):
        if node.data_type != "FLOAT":
            self.warn(f"Map Range node '{node.name}': {node.data_type.lower()} mapping is not understood")
            return None
        x = self.float(node.inputs["Value"])
        fmin, fmax, tmin, tmax = (self.float(node.inputs[n]) for n in ("From Min", "From Max", "To Min", "To Max"))
        with np.errstate(all="ignore"):
            f = np.where(fmax != fmin, (x - fmin) / np.where(fmax != fmin, fmax - fmin, 1.0), 0.0)
        mode = node.interpolation_type
        if mode == "STEPPED":
            steps = self.float(node.inputs["Steps"])
            f = np.where(steps > 0, np.floor(f * (steps + 1.0)) / np.where(steps > 0, steps, 1.0), f)
        elif mode == "SMOOTHSTEP":
            t = np.clip(f, 0.0, 1.0)
            f = t * t * (3.0 - 2.0 * t)
        elif mode == "SMOOTHERSTEP":
            t = np.clip(f, 0.0, 1.0)
            f = t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
        r = tmin + f * (tmax - tmin)
        if node.clamp and mode in ("LINEAR", "STEPPED"):
            r = np.clip(r, np.minimum(tmin, tmax), np.maximum(tmin, tmax))
        return r

    def _color_ramp(self, node, out):
        ramp = node.color_ramp
        if ramp.color_mode != "RGB" or ramp.interpolation not in ("LINEAR", "CONSTANT"):
            self.warn(f"ColorRamp '{node.name}': {ramp.color_mode}/{ramp.interpolation} interpolation is not "
                      "understood; read as linear RGB")
        fac = self.float(node.inputs["Fac"])
        pos = np.array([e.position for e in ramp.elements], float)
        col = np.array([list(e.color) for e in ramp.elements], float)  # RGBA
        order = np.argsort(pos, kind="stable")
        pos, col = pos[order], col[order]
        if ramp.interpolation == "CONSTANT":
            idx = np.clip(np.searchsorted(pos, fac, side="right") - 1, 0, len(pos) - 1)
            rgba = col[idx]
        else:
            rgba = np.stack([np.interp(fac, pos, col[:, k]) for k in range(4)], axis=-1)
        return rgba[..., 3] if out.name == "Alpha" else _Rgb(rgba[..., :3])

    def _mix(self, node):
        if node.type == "MIX_RGB":
            fac, a, b, kind = self.float(node.inputs[0]), self.color(node.inputs[1]), self.color(node.inputs[2]), "RGBA"
            blend, clamp_fac, clamp_out = node.blend_type, True, node.use_clamp
        else:
            kind = node.data_type
            ident = {s.identifier: s for s in node.inputs}
            if kind == "FLOAT":
                fac, a, b = self.float(ident["Factor_Float"]), self.float(ident["A_Float"]), self.float(ident["B_Float"])
            elif kind == "RGBA":
                fac, a, b = self.float(ident["Factor_Float"]), self.color(ident["A_Color"]), self.color(ident["B_Color"])
            else:
                self.warn(f"Mix node '{node.name}': {kind.lower()} mixing is not understood")
                return None
            blend, clamp_fac, clamp_out = getattr(node, "blend_type", "MIX"), node.clamp_factor, \
                getattr(node, "clamp_result", False)
        if clamp_fac:
            fac = np.clip(fac, 0.0, 1.0)
        f = fac[..., None] if kind == "RGBA" else fac
        if blend == "MIX" or kind == "FLOAT":
            r = a + f * (b - a)
        elif blend == "MULTIPLY":
            r = a * (1.0 - f + f * b)
        elif blend == "ADD":
            r = a + f * b
        else:
            self.warn(f"Mix node '{node.name}': blend {blend} is not understood; MIX is used")
            r = a + f * (b - a)
        r = np.clip(r, 0.0, 1.0) if clamp_out else r
        return _Rgb(r) if kind == "RGBA" else r

    # ------------------------------------------------------------------ closures

    def closure(self, socket) -> _Closure:
        empty = _Closure(self.zeros3(), self.zeros3(), self.zeros3(), [])
        src = self._source(socket)
        if src is None:
            return empty
        node, _out = src
        kind = node.type
        if kind == "ADD_SHADER":
            return self.closure(node.inputs[0]) + self.closure(node.inputs[1])
        if kind == "MIX_SHADER":
            fac = np.clip(self.float(node.inputs["Fac"]), 0.0, 1.0)
            return self.closure(node.inputs[1]).scaled(1.0 - fac) + self.closure(node.inputs[2]).scaled(fac)
        if kind == "PRINCIPLED_VOLUME":
            return self._principled(node)
        if kind == "VOLUME_SCATTER":
            dens = np.maximum(self.float(node.inputs["Density"]), 0.0)
            s = self.color(node.inputs["Color"]) * dens[..., None]
            return _Closure(s, self.zeros3(), self.zeros3(), [(s @ LUMINANCE, self._node_phase(node))])
        if kind == "VOLUME_COEFFICIENTS":  # Blender 5: the coefficients themselves, in 1/m
            s = np.maximum(self.color(node.inputs["Scatter Coefficients"]), 0.0)
            a = np.maximum(self.color(node.inputs["Absorption Coefficients"]), 0.0)
            e = np.maximum(self.color(node.inputs["Emission Coefficients"]), 0.0)
            return _Closure(s, a, e, [(s @ LUMINANCE, self._node_phase(node))])
        if kind == "VOLUME_ABSORPTION":
            dens = np.maximum(self.float(node.inputs["Density"]), 0.0)
            a = (1.0 - self.color(node.inputs["Color"])) * dens[..., None]
            if np.any(a < 0):
                self.warn(f"Volume Absorption '{node.name}': colour above 1 gives negative absorption; clamped to 0")
            return _Closure(self.zeros3(), np.maximum(a, 0.0), self.zeros3(), [])
        if kind == "EMISSION":  # on a volume: emitted radiance per unit length, W/(m^3 sr)
            e = self.color(node.inputs["Color"]) * self.float(node.inputs["Strength"])[..., None]
            return _Closure(self.zeros3(), self.zeros3(), np.maximum(e, 0.0), [])
        self.warn(f"node '{node.name}' ({node.bl_idname}) on the volume socket is not understood; "
                  "it adds no medium")
        return empty

    def _node_phase(self, node):
        """The phase of a Volume Scatter / Volume Coefficients node: its HG g (a float), or
        a core/numerics/phase.py phase for Rayleigh, Draine (Anisotropy, Alpha), Mie
        (Diameter, micrometres) and Fournier-Forand (Backscatter, IOR), as Cycles sets
        them up (svm_node_closure_volume). A linked parameter is read as its mean."""
        from ..core.numerics import phase as ph

        kind = getattr(node, "phase", "HENYEY_GREENSTEIN")

        def mean(name):
            return float(np.mean(self.float(node.inputs[name])))

        if kind == "HENYEY_GREENSTEIN":
            return mean("Anisotropy") if "Anisotropy" in node.inputs else 0.0
        if kind == "RAYLEIGH":
            return ph.Rayleigh()
        if kind == "DRAINE":
            return ph.Draine(min(max(mean("Anisotropy"), -0.999), 0.999), max(mean("Alpha"), 0.0))
        if kind == "MIE":
            return ph.Mie(max(mean("Diameter"), 0.0))
        if kind == "FOURNIER_FORAND":
            return ph.FournierForand(min(max(mean("Backscatter"), 1e-4), 0.5), max(mean("IOR"), 1.0 + 1e-3))
        self.warn(f"{node.bl_label} '{node.name}': the {kind.replace('_', '-').title()} phase function "
                  "is not modelled; Henyey-Greenstein with its Anisotropy is used")
        return mean("Anisotropy") if "Anisotropy" in node.inputs else 0.0

    def _principled(self, node) -> _Closure:
        inp = node.inputs
        dens = np.maximum(self.float(inp["Density"]), 0.0)
        color = self.color(inp["Color"])
        for label, target in (("Density Attribute", "density"), ("Color Attribute", "color")):
            name = inp[label].default_value if label in inp else getattr(node, label.lower().replace(" ", "_"), "")
            if not name:
                continue
            grid = self.attributes.get(name)
            if grid is None:
                if self.attributes:
                    self.warn(f"Principled Volume '{node.name}': {label} '{name}' names no float grid here; "
                              "ignored (Cycles finds no such attribute)")
                continue
            if target == "density":
                dens = dens * np.maximum(np.asarray(grid, float), 0.0)
            else:
                color = color * np.asarray(grid, float)[..., None]
        absorption = self.color(inp["Absorption Color"])
        g = float(np.mean(self.float(inp["Anisotropy"])))
        color = np.clip(color, 0.0, None)
        absorption = np.clip(absorption, 0.0, None)
        s = color * dens[..., None]
        a = np.maximum(1.0 - color, 0.0) * np.maximum(1.0 - np.sqrt(absorption), 0.0) * dens[..., None]
        return _Closure(s, a, self._principled_emission(node), [(s @ LUMINANCE, g)])

    def _principled_emission(self, node):
        """Cycles' svm_node_principled_volume: Emission Strength x Emission Color, plus
        blackbody Tint x sigma_SB 1e-6 / pi x mix(1, T^4, Intensity) x blackbody_rgb(T),
        T = Temperature x (Temperature Attribute's grid, when present); W/(m^3 sr), not
        multiplied by the density."""
        inp = node.inputs
        e = self.color(inp["Emission Color"]) * np.maximum(self.float(inp["Emission Strength"]), 0.0)[..., None]
        intensity = self.float(inp["Blackbody Intensity"])
        if np.any(intensity > 0):
            from .blender_units import blackbody_rgb

            temp = self.float(inp["Temperature"])
            name = inp["Temperature Attribute"].default_value if "Temperature Attribute" in inp else ""
            grid = self.attributes.get(name) if name else None
            if grid is not None:
                temp = temp * np.maximum(np.asarray(grid, float), 0.0)
            elif name and self.attributes:
                self.warn(f"Principled Volume '{node.name}': Temperature Attribute '{name}' names no float grid "
                          "here; the Temperature alone is used (Cycles finds no such attribute)")
            temp = np.maximum(temp, 0.0)
            bb = STEFAN_BOLTZMANN * 1e-6 / np.pi * ((1.0 - intensity) + intensity * temp**4)
            bb = np.where(intensity > 0, bb, 0.0)
            e = e + self.color(inp["Blackbody Tint"]) * bb[..., None] * blackbody_rgb(temp)
        return np.maximum(e, 0.0)


def volume_coefficients(material, attributes: dict, shape, where: str, warnings: list[str]):
    """The VolumeCoefficients of ``material``'s volume graph, or None when it has none."""
    socket = volume_output_socket(material)
    if socket is None or not socket.is_linked:
        return None
    ev = _Evaluator(attributes, shape, where, warnings)
    c = ev.closure(socket)
    others = [(pw, p) for pw, p in c.phase if not isinstance(p, float)]
    if others:
        return _other_phase(c, others, ev)
    g = _combined_g(c.phase, ev)
    g = min(max(g, -0.999), 0.999)
    return VolumeCoefficients(c.sigma_s, c.sigma_a, c.emission, g, ev.reads_attributes)


def _other_phase(c, others, ev):
    """One medium's phase when a closure has a phase other than HG: that phase when every
    scattering closure has it; else the one that scatters most, with a warning."""
    weight = [float(np.sum(pw)) for pw, _ in c.phase]
    main = c.phase[int(np.argmax(weight))][1]
    if any(p != main for _, p in c.phase):
        ev.warn("scattering closures with different phase functions are read as the one that scatters most "
                f"({type(main).__name__ if not isinstance(main, float) else 'Henyey-Greenstein'})")
    if isinstance(main, float):
        return VolumeCoefficients(c.sigma_s, c.sigma_a, c.emission, min(max(main, -0.999), 0.999),
                                  ev.reads_attributes)
    return VolumeCoefficients(c.sigma_s, c.sigma_a, c.emission, main.g, ev.reads_attributes, main)


def _combined_g(phase, ev) -> float:
    """One HG g for the medium: exact when every scattering closure has the same g; else
    the scattering-weighted mean, with a warning (Cycles samples a mixture of lobes)."""
    if not phase:
        return 0.0
    gs = np.array([g for _, g in phase])
    if np.ptp(gs) <= 1e-9:
        return float(gs[0])
    w = np.array([float(np.sum(pw)) for pw, _ in phase])
    ev.warn(f"scattering closures with different anisotropies {sorted(set(gs.round(3).tolist()))} are "
            "merged into one Henyey-Greenstein lobe (their scattering-weighted mean g)")
    return float((w * gs).sum() / max(w.sum(), 1e-30))
