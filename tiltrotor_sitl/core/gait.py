"""Gait planning with the Two Color Map Theorem (paper §3, docs/model.md §4).

A gait is data: a closed, directed path of (alpha1, alpha2), a period, a colour
branch (blue or red), a residual sign and an optional bias factor on alpha3 and
alpha4.  alpha3 and alpha4 are then the colour's robust partners:

* blue: alpha3 = alpha1,      alpha4 = alpha2 + l pi
* red:  alpha3 = alpha1 + pi, alpha4 = alpha2 + l pi

with l in {0, 1} chosen so that the residual D_z has the gait's sign.  On these
planes (plane A and its pi-shifted copies) D_x = D_y = 0, so det Delta =
cos(phi) D_z / m is non-zero at every |phi| < pi/2 and every theta.  [docs/model.md §4;
"blue is alpha3 = alpha1" is our naming, the paper's figures being unavailable.]

A gait is checked before it flies (:func:`check_gait`): crossing the residual-sign
curve tan(alpha1) - tan(alpha2) = 2 K_m / (K_f L) or asking for tilts beyond the
limits is refused; an off-surface (e.g. biased) gait and a gait whose hover the
saturation cannot give fly with a warning.  Every finding names its instant.

The theorem itself (the robust partners of (alpha1, alpha2), the residual and its sign
curve, the colour map, planes B-D) is :mod:`.colour_map`; this module is the gaits built
on it.  Pure: no I/O, no clocks.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import backend, layout
from .colour_map import Colour, plane_a_residual, residual_curve_slope, residual_sign_factor
from .model import d_components, hover_det, thrust_matrix, torque_matrix
from .params import SimConfig, VehicleParams
from ..errors import ConfigError, GaitError

# --------------------------------------------------------------------- paths (data)
@dataclass(frozen=True)
class ConstantPath:
    """A fixed (alpha1, alpha2)."""

    point_rad: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class RectanglePath:
    """An axis-aligned rectangle in the (alpha1, alpha2) plane, walked at constant speed
    along its perimeter, starting at the (+, +) corner; counter-clockwise unless
    ``clockwise``.  alpha(t) is continuous, with kinks at the corners."""

    center_rad: tuple[float, float] = (0.0, 0.0)
    half_width_rad: tuple[float, float] = (0.1, 0.1)
    clockwise: bool = False


@dataclass(frozen=True)
class CirclePath:
    """An ellipse (a circle when the radii match), starting at angle 0 (+alpha1 side)."""

    center_rad: tuple[float, float] = (0.0, 0.0)
    radius_rad: tuple[float, float] = (0.1, 0.1)
    clockwise: bool = False


Path = ConstantPath | RectanglePath | CirclePath


@dataclass(frozen=True)
class GaitSpec:
    name: str
    path: Path
    period_s: float
    colour: Colour = "blue"
    #: the sign the residual D_z keeps along the gait (+1: Fig. 2's map, -1: Fig. 3's)
    residual_sign: int = 1
    #: scale alpha3 and alpha4 by this (the paper's biased gaits use 0.8)
    bias: float = 1.0
    description: str = ""

    def __post_init__(self) -> None:
        if not (isinstance(self.period_s, (int, float)) and math.isfinite(self.period_s) and self.period_s > 0):
            raise GaitError(self.name, f"period_s must be a finite number > 0, got {self.period_s!r}")
        if self.colour not in ("blue", "red"):
            raise GaitError(self.name, f"colour must be 'blue' or 'red', got {self.colour!r}")
        if self.residual_sign not in (1, -1):
            raise GaitError(self.name, f"residual_sign must be +1 or -1, got {self.residual_sign!r}")
        if not (isinstance(self.bias, (int, float)) and math.isfinite(self.bias) and self.bias > 0):
            raise GaitError(self.name, f"bias must be a finite number > 0, got {self.bias!r}")
        for name in ("center_rad", "half_width_rad", "radius_rad", "point_rad"):
            vals = getattr(self.path, name, None)
            if vals is not None and not all(math.isfinite(float(v)) for v in vals):
                raise GaitError(self.name, f"path.{name} must be finite, got {vals!r}")
        for name in ("half_width_rad", "radius_rad"):
            vals = getattr(self.path, name, None)
            if vals is not None and any(float(v) < 0 for v in vals):
                raise GaitError(self.name, f"path.{name} must be >= 0, got {vals!r}")

    def biased(self, factor: float = 0.8) -> "GaitSpec":
        """The paper's biased gait: alpha3 and alpha4 scaled to ``factor`` (§3.2)."""
        return dataclasses.replace(self, name=f"{self.name}-biased", bias=factor,
                                   description=f"{self.name} with alpha3, alpha4 scaled to {factor:g}")


# --------------------------------------------------------------------- built-in gaits
#: The paper's Fig. 4 is not available; its text says a periodic gait is "an enclosed
#: rectangular (defined with direction)" in the alpha1-alpha2 plane, that Gait 1 is blue
#: and Gaits 2 and 3 are red, and Figs. 5-7 show unacceptable attitudes for every biased
#: gait.  We therefore use [ours]:
#:  * Gait 1: the rectangle alpha1 in [-0.6, 0], alpha2 in [0, 0.6] rad (centre (-0.3, 0.3),
#:    half-width 0.3), counter-clockwise from the (0, 0.6) corner, 10 s per lap, blue,
#:    positive residual.  It lies on the side of the residual-sign curve that holds hover
#:    (tan a1 - tan a2 <= 0 < 0.3373), near the anti-diagonal a1 = -a2 where the yaw drag
#:    of the tilted pairs balances, so its hover needs 229-467 rad/s: inside the saturation.
#:    Tilts of up to 0.6 rad make its biased version leave the surface far enough to show
#:    unacceptable attitudes inside |phi|, |theta| <= 80 deg (a +-0.1 rad gait would not).
#:  * Gait 2: the same rectangle, red: rotors 3 and 4 are turned over (alpha3 = alpha1 + pi,
#:    alpha4 = alpha2 + pi keeps the residual positive).
#:  * Gait 3: a circle of radius 0.3 rad about the same centre, red, 10 s per lap: a second
#:    red path of a different shape.
#: All are continuous in time and attitude-robust; only Gait 1 can hover with the fixed
#: spin directions (docs/model.md §4 worked example).
GAIT_CENTER_RAD = (-0.3, 0.3)
GAIT_HALF_WIDTH_RAD = 0.3
BUILTIN_GAITS: dict[str, GaitSpec] = {}


def _register(spec: GaitSpec) -> None:
    BUILTIN_GAITS[spec.name] = spec
    b = spec.biased(0.8)
    BUILTIN_GAITS[b.name] = b


_RECT = RectanglePath(GAIT_CENTER_RAD, (GAIT_HALF_WIDTH_RAD, GAIT_HALF_WIDTH_RAD))
_register(GaitSpec("gait1", _RECT, 10.0, "blue", 1,
                   description="rectangle a1 in [-0.6, 0], a2 in [0, 0.6] rad, ccw, 10 s, blue (a3 = a1, a4 = a2)"))
_register(GaitSpec("gait2", _RECT, 10.0, "red", 1,
                   description="rectangle a1 in [-0.6, 0], a2 in [0, 0.6] rad, ccw, 10 s, red "
                               "(a3 = a1 + pi, a4 = a2 + pi)"))
_register(GaitSpec("gait3", CirclePath(GAIT_CENTER_RAD, (GAIT_HALF_WIDTH_RAD, GAIT_HALF_WIDTH_RAD)), 10.0, "red", 1,
                   description="circle of radius 0.3 rad about (-0.3, 0.3), ccw, 10 s, red (a3 = a1 + pi, a4 = a2 + pi)"))
BUILTIN_GAITS["hover"] = GaitSpec("hover", ConstantPath((0.0, 0.0)), 1.0, "blue", 1,
                                  description="alpha = 0: the plain quadrotor")


_PATHS = {"constant": ConstantPath, "rectangle": RectanglePath, "circle": CirclePath}


def gait_from_mapping(table) -> GaitSpec:
    """A gait from a TOML ``[gait]`` table, e.g.::

        [gait]
        name = "wide"
        path = "rectangle"            # constant | rectangle | circle
        center_rad = [0.0, 0.0]
        half_width_rad = [0.3, 0.3]   # rectangle; circle: radius_rad; constant: point_rad
        clockwise = false
        period_s = 10.0
        colour = "blue"               # blue | red
        residual_sign = 1             # +1 | -1
        bias = 1.0

    Unknown keys and bad values raise ConfigError naming the key."""
    data = dict(table)
    kind = data.pop("path", "rectangle")
    if kind not in _PATHS:
        raise ConfigError("gait.path", f"must be one of {', '.join(_PATHS)}, got {kind!r}")
    path_cls = _PATHS[kind]
    path_keys = {f.name for f in dataclasses.fields(path_cls)}
    spec_keys = {"name", "period_s", "colour", "residual_sign", "bias", "description"}
    for key in data:
        if key not in path_keys | spec_keys:
            raise ConfigError(f"gait.{key}", f"unknown key for a {kind} gait (known: path, "
                              f"{', '.join(sorted(path_keys | spec_keys))})")
    path_args = {}
    for k in path_keys & data.keys():
        v = data[k]
        if k == "clockwise":
            if not isinstance(v, bool):
                raise ConfigError("gait.clockwise", f"must be true or false, got {v!r}")
            path_args[k] = v
        else:
            if (not isinstance(v, list) or len(v) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
                raise ConfigError(f"gait.{k}", f"must be a list of two numbers, got {v!r}")
            path_args[k] = (float(v[0]), float(v[1]))
    spec_args = {k: data[k] for k in spec_keys & data.keys()}
    spec_args.setdefault("name", "custom")
    spec_args.setdefault("period_s", 10.0)
    try:
        return GaitSpec(path=path_cls(**path_args), **spec_args)
    except GaitError as exc:
        raise ConfigError("gait", exc.reason) from None


def resolve_gait(gait: "str | GaitSpec") -> GaitSpec:
    """A config's gait: a built-in name or a GaitSpec."""
    return gait if isinstance(gait, GaitSpec) else get_gait(gait)


def get_gait(name: str) -> GaitSpec:
    try:
        return BUILTIN_GAITS[name]
    except KeyError:
        raise GaitError(name, f"unknown gait (built-in: {', '.join(BUILTIN_GAITS)})") from None


# --------------------------------------------------------------------- evaluation
def gait_array(spec: GaitSpec, vehicle: VehicleParams) -> np.ndarray:
    """Pack a gait into the kernel's G array, choosing l so D_z has the gait's sign at t = 0."""
    G = np.zeros(layout.N_G)
    p = spec.path
    if isinstance(p, ConstantPath):
        G[layout.G_KIND] = layout.GAIT_CONSTANT
        G[layout.G_C1], G[layout.G_C2] = p.point_rad
    elif isinstance(p, RectanglePath):
        G[layout.G_KIND] = layout.GAIT_RECTANGLE
        G[layout.G_C1], G[layout.G_C2] = p.center_rad
        G[layout.G_H1], G[layout.G_H2] = p.half_width_rad
        G[layout.G_DIR] = -1.0 if p.clockwise else 1.0
    elif isinstance(p, CirclePath):
        G[layout.G_KIND] = layout.GAIT_CIRCLE
        G[layout.G_C1], G[layout.G_C2] = p.center_rad
        G[layout.G_H1], G[layout.G_H2] = p.radius_rad
        G[layout.G_DIR] = -1.0 if p.clockwise else 1.0
    else:  # pragma: no cover - the type union is closed
        raise GaitError(spec.name, f"unknown path type {type(p).__name__}")
    G[layout.G_PERIOD] = spec.period_s
    G[layout.G_K3] = 0.0 if spec.colour == "blue" else 1.0
    G[layout.G_BIAS] = 1.0
    a0, _ = backend.gait_alpha_many(np.zeros(1), G)
    base = float(np.sign(plane_a_residual(a0[0, 0], a0[0, 1], vehicle)))
    k = G[layout.G_K3]
    G[layout.G_L4] = 0.0 if ((-1) ** k) * base == spec.residual_sign else 1.0
    G[layout.G_BIAS] = spec.bias
    return G


def alpha_at(spec: GaitSpec, t_s, vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """alpha(t) (n, 4) and the gait phase (n,) for an array of instants."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    return backend.gait_alpha_many(t, gait_array(spec, vehicle))


@dataclass(frozen=True)
class GaitCheck:
    gait: str
    warnings: tuple[str, ...]
    #: predicted to fail under the sign-fixed saturation (hover unreachable)
    predicts_saturation: bool
    on_surface: bool


def hover_rotor_speeds(alpha: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Signed rotor speeds that hover level at tilts alpha (n, 4): solve
    [tau(alpha) ; F_z(alpha)] w = [0, 0, 0, m g] and take sign(w) sqrt|w|."""
    a = np.atleast_2d(alpha)
    A = np.concatenate([torque_matrix(a, vehicle), thrust_matrix(a, vehicle)[:, 2:3, :]], axis=1)
    rhs = np.zeros((a.shape[0], 4))
    rhs[:, 3] = vehicle.mass_kg * vehicle.gravity_m_s2
    try:
        w = np.linalg.solve(A, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        # an exactly singular [tau; F_z] somewhere on the period: no finite hover there, which
        # the feasibility check reads as "out of the saturation's reach" (row by row would name it)
        w = np.array([np.linalg.lstsq(a_i, r_i, rcond=None)[0] if abs(np.linalg.det(a_i)) > 0 else
                      np.full(4, np.inf) for a_i, r_i in zip(A, rhs)])
    return np.sign(w) * np.sqrt(np.abs(w))


def check_gait(spec: GaitSpec, config: SimConfig, samples: int = 2000) -> GaitCheck:
    """Check a gait over one period before it flies.  Raises GaitError for what must not fly;
    returns the warnings for what flies anyway (each naming its instant)."""
    vehicle, limits = config.vehicle, config.limits
    t = np.linspace(0.0, spec.period_s, samples, endpoint=False)
    alpha, _ = alpha_at(spec, t, vehicle)
    if not np.all(np.isfinite(alpha)):
        i = int(np.argmin(np.all(np.isfinite(alpha), axis=1)))
        raise GaitError(spec.name, "tilts are not finite", float(t[i]))

    # 1. the residual-sign boundaries: the (alpha1, alpha2) path may cross none of them.
    # Plane A's residual is (a c2 - b s2)(a c1 + b s1)(2 b c1 c2 - a sin(a1 - a2)) (docs/model.md §4):
    # besides the curve tan a1 - tan a2 = 2 K_m / (K_f L), its first two factors vanish on the
    # lines tan a2 = K_f L / K_m and tan a1 = -K_f L / K_m.  Across any of them a colour's alpha4
    # would have to jump by pi.
    a = vehicle.k_f_N_s2_rad2 * vehicle.arm_length_m
    b = vehicle.k_m_N_m_s2_rad2
    a1, a2 = alpha[:, 0], alpha[:, 1]
    boundaries = (
        (residual_sign_factor(a1, a2, vehicle),
         f"the residual-sign curve tan a1 - tan a2 = {residual_curve_slope(vehicle):.4f}"),
        (a * np.cos(a2) - b * np.sin(a2), f"the residual-zero line tan a2 = K_f L / K_m = {a / b:.4f}"),
        (a * np.cos(a1) + b * np.sin(a1), f"the residual-zero line tan a1 = -K_f L / K_m = {-a / b:.4f}"),
    )
    for f, what in boundaries:
        s0 = np.sign(f[0])
        bad = np.nonzero((np.sign(f) != s0) | (f == 0.0))[0]
        if s0 == 0.0 or bad.size:
            i = 0 if s0 == 0.0 else int(bad[0])
            raise GaitError(
                spec.name,
                f"the (alpha1, alpha2) path crosses {what} (alpha1 = {alpha[i, 0]:.4f}, alpha2 = "
                f"{alpha[i, 1]:.4f} rad): this breaks the Two Color Map Theorem, and Delta is singular at "
                f"every attitude there",
                float(t[i]))

    # 2. tilt limits
    for j in range(4):
        lo = np.nonzero(alpha[:, j] < limits.tilt_min_rad)[0]
        hi = np.nonzero(alpha[:, j] > limits.tilt_max_rad)[0]
        for idx, bound, name in ((lo, limits.tilt_min_rad, "tilt_min_rad"), (hi, limits.tilt_max_rad, "tilt_max_rad")):
            if idx.size:
                i = int(idx[0])
                raise GaitError(spec.name, f"tilt {j + 1} = {alpha[i, j]:.4f} rad is beyond limits.{name} = "
                                f"{bound:.4f} rad", float(t[i]))

    # 3. singular at every attitude (D_x = D_y = D_z = 0, e.g. plane D)
    dx, dy, dz = d_components(alpha, vehicle)
    scale = hover_det(vehicle) * vehicle.mass_kg
    allzero = np.nonzero(np.sqrt(dx ** 2 + dy ** 2 + dz ** 2) < 1e-9 * scale)[0]
    if allzero.size:
        i = int(allzero[0])
        raise GaitError(spec.name, "D_x = D_y = D_z = 0 (plane D or equivalent): Delta is singular at every attitude",
                        float(t[i]))

    warnings: list[str] = []
    # 4. off the gait surface: attitude-sensitive
    lateral = np.sqrt(dx ** 2 + dy ** 2)
    on_surface = bool(np.all(lateral <= 1e-9 * np.abs(dz)))
    if not on_surface:
        i = int(np.argmax(lateral / np.maximum(np.abs(dz), 1e-300)))
        warnings.append(
            f"off the gait surface (D_x, D_y != 0), so Delta depends on the attitude and some attitudes "
            f"are singular; worst at t = {t[i]:.3f} s with |(D_x, D_y)|/|D_z| = {lateral[i] / abs(dz[i]):.3g}")
    elif np.any(np.sign(dz) != np.sign(dz[0])):
        i = int(np.nonzero(np.sign(dz) != np.sign(dz[0]))[0][0])
        raise GaitError(spec.name, "the residual D_z changes sign along the gait (a colour change)", float(t[i]))

    # 5. hover feasibility under the saturation
    predicts = False
    speeds = hover_rotor_speeds(alpha, vehicle)
    signs = np.asarray(vehicle.spin_signs)
    if limits.reversible_motors:
        over = np.abs(speeds) > limits.rotor_speed_max_rad_s
        wrong = np.zeros_like(over)
    else:
        mag = speeds * signs
        wrong = mag < 0
        over = (mag > limits.rotor_speed_max_rad_s) | ((mag >= 0) & (mag < limits.rotor_speed_min_rad_s))
    bad_rows = np.nonzero(np.any(wrong | over, axis=1))[0]
    if bad_rows.size:
        predicts = True
        i = int(bad_rows[0])
        j = int(np.nonzero((wrong | over)[i])[0][0])
        if wrong[i, j]:
            why = (f"rotor {j + 1} would have to spin at {speeds[i, j]:+.0f} rad/s, against its fixed direction "
                   f"({'+' if signs[j] > 0 else '-'}); the sign-fixed saturation clips it")
        else:
            why = (f"rotor {j + 1} would need |{speeds[i, j]:.0f}| rad/s, outside "
                   f"[{limits.rotor_speed_min_rad_s:g}, {limits.rotor_speed_max_rad_s:g}]")
        warnings.append(f"hover is out of the saturation's reach at t = {t[i]:.3f} s: {why}. "
                        f"Expect the run to end LOST_CONTROL (the paper's result for red gaits); "
                        f"--reversible-motors lifts this")
    return GaitCheck(spec.name, tuple(warnings), predicts, on_surface)
