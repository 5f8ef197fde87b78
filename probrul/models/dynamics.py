"""5-DOF bearing dynamic model (eqs. 6-13 of the paper), integrated by fixed-step RK4 in numba.

Degrees of freedom (eq. 6): inner race and shaft ``x_s, y_s``; outer race and pedestal
``x_p, y_p``; a unit resonator ``y_r`` sprung on the pedestal that stands for the housing's
high-frequency response. ``+y`` is the direction of the applied radial load (and of gravity),
so the load zone is centred on the ball angle ``theta = pi/2`` (eq. 8 measures ``theta`` from
``+x`` towards ``+y``).

Accelerometer channels (returned in g):
    horizontal = d^2 x_p / dt^2  (outer race / pedestal, x)
    vertical   = d^2 y_r / dt^2  (unit resonator, y)

How Table III is read (a consistent reading, not the printed one)
-----------------------------------------------------------------
1. *The balls carry the load.* Taken literally, eq. 6 ties the shaft to the ground through
   ``k_s``: the static deflection F_s / k_s is 28.3 um (XJTU-SY, 12 kN) or 9.4 um (PRONOSTIA,
   4 kN), less than the clearance C_r (30 um, 50 um), so no ball ever touches a race and a defect
   makes no signal. probrul reads ``k_s, c_s`` as the shaft's flexibility about its *loaded*
   position: the spring's rest position is the static equilibrium in which the tested bearing's
   balls carry its share of the load (``load_share`` x F_s, plus the shaft weight), i.e.
   ``k_s (x_s - x_s0)`` in eq. 6. ``k_s`` still sets the dynamics around that state.
   ``static_contact_forces`` exposes the equilibrium so tests can check the balance.
2. *Clearance reduces deformation.* Eq. 10 prints ``+ C_r``; a clearance is a gap the races must
   close before a ball is compressed, so probrul uses
   ``delta_j = (x_s - x_p) cos theta_j + (y_s - y_p) sin theta_j - C_r - eta_j``.
3. *A defect removes material,* so its displacement excitation ``eta`` (eqs. 11-13) is
   subtracted from ``delta_j``: a ball over a defect is unloaded, then re-loaded as it rolls out,
   which excites the structure once per ball pass.
4. *Newton's third law.* The contact force acts as ``-F`` on the inner race and ``+F`` on the
   outer race in both x and y (eq. 6 prints ``-F_x`` for the outer race).

Defect profiles (angle ``psi`` of a ball past the defect's leading edge, span ``dphi``)
--------------------------------------------------------------------------------------
- crack, eqs. 11-12: a tent ``peak * sin(psi) / sin(dphi/2)`` rising to the middle and falling
  symmetrically, ``peak = min(H_max, depth)`` with ``H_max = d/2 - sqrt((d/2)^2 - (L/2)^2)``
  (eq. 12): the ball dips until it rests on both edges, or on the bottom if the crack is shallower.
- spall, eq. 13: rolling-in over ``dphi_r``, bottom at ``depth``, rolling-out over ``dphi_r``,
  with ``dphi_r`` the arc over which a ball of diameter d descends by the depth:
  ``sqrt(depth (d - depth)) / R_race``. A spall narrower than ``2 dphi_r`` never reaches bottom.
Both are ``max(0, min(peak, A sin(psi), A sin(dphi - psi)))``, which also vanishes outside the
defect, so the kernel needs no branch. Spans are arc lengths over the contact raceway radius
``(D_m +- d)/2`` (see ``race_radius``). An outer-race defect is fixed (centred in the load zone by
default); an inner-race defect turns with the shaft and passes the load zone once a revolution.

Ball defect (``location="ball"``): a defect on one rolling element, ball 0. Rolling on the outer
race, a ball spins relative to the cage ``D_m/d + cos alpha`` times per cage turn (BSF / FTF), and
its defect meets a race twice per spin, the outer race and half a spin later the inner, so for
ball 0 ``psi`` is twice its spin angle (less the defect's angle): impacts at 2 x BSF. The one
contact deformation ``delta_0`` of eq. 10 stands for both contacts, so both impacts lower it
alike: the envelope holds 2 x BSF and its harmonics, not the odd multiples of BSF that unequal
impacts on the two races would add. Ball 0 travels with the cage, so its impacts are loaded only while it crosses the load zone,
once per cage turn: sidebands at +- FTF and a line at FTF. The profile is eqs. 11-13 on the ball's
surface (the race taken as flat against the defect), in ``psi`` units: a width L spans
``L / (d/2)`` of spin, ``L / (d/4)`` of ``psi``, so ``race_radius`` is d/4 and the span limit pi/2
caps L at ``pi d / 8``, an eighth of the ball's circumference. The other balls' profile is zero
(a per-ball mask on the ball angles in psi, see ``_contact_forces``).

Cage speed: eq. 9 gives the cage's angular speed; ``cage_speed_factor`` (scalar or one per
particle) multiplies it, which is how rolling-element slip (factor ``1 - s``) enters
(``probrul.models.extensions``); a ball defect's ``psi`` is a multiple of the cage angle, so its
2 x BSF drops by the same factor. With one speed for the batch the ball angles are computed once
per step and shared, and the contact sum runs ball by ball across the particles, skipping the
balls that no particle's races can touch (``_contact_forces_shared``); with one speed per particle
the balls are rotated per particle and every ball is evaluated (about 2.5 times slower).

Numerics: classic RK4 with ``substeps`` internal steps per output sample (step ``1/(fs substeps)``),
started at the static equilibrium with zero velocity; the first ``settle_s`` seconds are
discarded. Particles are independent rows of one batch, run in parallel with ``prange``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from probrul.bearings import BearingGeometry
from probrul.errors import SimulationError

GRAVITY = 9.80665  # m/s^2, also the g of the output unit

# Columns of the per-particle mechanical parameter matrix handed to the kernel.
MECH_FIELDS = (
    "mass_shaft",
    "mass_pedestal",
    "mass_resonator",
    "stiffness_shaft",
    "stiffness_pedestal",
    "stiffness_resonator",
    "damping_shaft",
    "damping_pedestal",
    "damping_resonator",
    "contact_stiffness",
    "radial_clearance",
    "eccentricity",
)
N_STATES = 10  # x_s, y_s, x_p, y_p, y_r and their velocities
# The state whose derivative (an acceleration) the vertical channel reads, by sensor.
SENSORS = {"paper": 9, "pedestal": 8}
# Fast-math flags for loops that vectorise across particles: without reassociation a particle's
# arithmetic is the same in the vector body as in the scalar remainder, so its numbers do not
# depend on where the batch puts it.
_NO_REASSOC = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}
DEFAULT_SUBSTEPS = 4  # 1/102400 s at 25.6 kHz: see tests/models/test_dynamics_convergence.py


@dataclass(frozen=True)
class Defect:
    """A defect. ``location``: "none", "outer", "inner" (race) or "ball" (on ball 0);
    ``stage``: "crack" or "spall".

    ``width_m`` is the circumferential width L (m), ``depth_m`` the depth h (m).
    ``angle_rad`` is where the defect's leading edge sits at t = 0: a race angle (default:
    centred on the load zone), or for a ball defect twice the spin angle still to turn before
    its leading edge meets a race (default: its centre meets one at t = 1 / (8 BSF), a quarter of
    the impact period). Healthy bearings use ``Defect()``.
    """

    location: str = "none"
    stage: str = "spall"
    width_m: float = 0.0
    depth_m: float = 0.0
    angle_rad: float | None = None


def mech_matrix(geometry: BearingGeometry, n: int, overrides: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """(n, len(MECH_FIELDS)) float64 mechanical parameters, Table III values unless overridden.

    ``overrides`` maps a field of ``MECH_FIELDS`` to a scalar or an (n,) array, which is how the
    ensemble of reference models of eq. 16 perturbs masses, stiffness and damping.
    """
    mech = np.empty((n, len(MECH_FIELDS)))
    for i, name in enumerate(MECH_FIELDS):
        mech[:, i] = getattr(geometry, name)
    for name, value in (overrides or {}).items():
        if name not in MECH_FIELDS:
            raise SimulationError(f"unknown model parameter {name!r}; valid: {', '.join(MECH_FIELDS)}")
        mech[:, MECH_FIELDS.index(name)] = value
    if not np.all(np.isfinite(mech)) or np.any(mech[:, :10] <= 0) or np.any(mech[:, 10:] < 0):
        raise SimulationError("model parameters must be finite, masses/stiffness/damping/K positive")
    return mech


def race_radius(geometry: BearingGeometry, location: str) -> float:
    """Radius (m) of the raceway where the balls touch it: (D_m +- d) / 2; d / 4 for "ball".

    Derived rather than read from Table III's race diameters, which for XJTU-SY (39.80/29.30 mm)
    are not the contact diameters (D_m +- d = 42.47/26.63 mm); for PRONOSTIA both agree.
    A ball defect's ``psi`` is twice the spin angle (module docstring), so an arc L on the ball
    (radius d/2) spans L / (d/4) of it.
    """
    if location == "ball":
        return 0.25 * geometry.ball_diameter
    sign = -1.0 if location == "inner" else 1.0
    return 0.5 * (geometry.pitch_diameter + sign * geometry.ball_diameter)


def defect_profile(
    geometry: BearingGeometry, location: str, stage: np.ndarray, width_m: np.ndarray, depth_m: np.ndarray
) -> np.ndarray:
    """(n, 5) profile constants [span dphi (rad), slope A (m), peak (m), sin dphi, cos dphi].

    ``stage`` is an (n,) array of "crack"/"spall" (or bools, True = spall); widths and depths
    are (n,) arrays in m. A zero width or depth gives a zero profile.
    """
    width = np.asarray(width_m, dtype=float)
    depth = np.asarray(depth_m, dtype=float)
    spall = np.asarray(stage) == "spall" if np.asarray(stage).dtype.kind in "US" else np.asarray(stage, bool)
    spall = np.broadcast_to(spall, width.shape)
    out = np.zeros(width.shape + (5,))
    out[..., 4] = 1.0
    if location == "none":
        return out
    radius = race_radius(geometry, location)
    half_d = 0.5 * geometry.ball_diameter
    width = np.minimum(width, geometry.ball_diameter * 0.999)  # eq. 12 needs L < d for the crack
    span = width / radius
    h_max = half_d - np.sqrt(half_d**2 - (0.5 * width) ** 2)  # eq. 12
    crack_peak = np.minimum(h_max, depth)
    depth_c = np.minimum(depth, half_d)
    roll_in = np.sqrt(depth_c * (geometry.ball_diameter - depth_c)) / radius  # dphi_r of eq. 13
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(spall, depth / np.sin(roll_in), crack_peak / np.sin(0.5 * span))
    peak = np.where(spall, depth, crack_peak)
    active = (width > 0) & (depth > 0)
    out[..., 0] = np.where(active, span, 0.0)
    out[..., 1] = np.where(active, slope, 0.0)
    out[..., 2] = np.where(active, peak, 0.0)
    out[..., 3] = np.sin(out[..., 0])
    out[..., 4] = np.cos(out[..., 0])
    return out


def _validate_spall_width(geometry: BearingGeometry, location: str, width_m: np.ndarray) -> None:
    radius = race_radius(geometry, location)
    if np.any(np.asarray(width_m) / radius >= 0.5 * math.pi):
        where = "an eighth of the ball's circumference" if location == "ball" else "a quarter of the race"
        raise SimulationError(
            f"defect width up to {np.max(width_m) * 1e3:.2f} mm spans {where} or more "
            f"(span {np.max(width_m) / radius:.2f} rad); the defect model holds for spans below pi/2"
        )


@njit(cache=True, fastmath=True, error_model="numpy")
def _angles(t, omega_s, omega_c, gain_d, omega_d, phase0, trig):
    """cos/sin of the cage angle, of ball 0 past the defect's leading edge, and of the shaft angle.

    Ball 0's psi advances at ``gain_d omega_c - omega_d``: ``gain_d`` is 1 for a race defect
    (``omega_d`` the race's speed) and 2 BSF / FTF for a ball defect (``omega_d`` 0), see
    ``_kinematics``. The defect profile is written in sin(psi) and sin(span - psi), which are
    2 pi periodic, so psi needs no wrapping. These six values are shared by every particle of a
    batch.
    """
    base = (gain_d * omega_c - omega_d) * t - phase0
    trig[0] = math.cos(omega_c * t)
    trig[1] = math.sin(omega_c * t)
    trig[2] = math.cos(base)
    trig[3] = math.sin(base)
    trig[4] = math.cos(omega_s * t)
    trig[5] = math.sin(omega_s * t)


@njit(cache=True, fastmath=True, error_model="numpy")
def _rotate(src, rot, dst):
    """Advance the three angles of ``_angles`` by the half step whose cos/sin are in ``rot``.

    ``src``, ``rot``, ``dst`` are (G, 6): one row per cage-speed group (see ``_group_angles``).
    """
    for g in range(src.shape[0]):
        for k in range(3):
            c, s = src[g, 2 * k], src[g, 2 * k + 1]
            dst[g, 2 * k] = c * rot[g, 2 * k] - s * rot[g, 2 * k + 1]
            dst[g, 2 * k + 1] = s * rot[g, 2 * k] + c * rot[g, 2 * k + 1]


@njit(cache=True, fastmath=True, error_model="numpy")
def _group_angles(t, omega_s, omega_c, gain_d, omega_d, phase0, trig):
    """``_angles`` for each cage speed ``omega_c`` (G,) into the rows of ``trig`` (G, 6).

    G is 1 (every particle turns at the cage speed of eq. 9) or the number of particles (a
    per-particle cage speed, e.g. rolling-element slip, ``probrul.models.extensions``).
    """
    for g in range(omega_c.shape[0]):
        _angles(t, omega_s, omega_c[g], gain_d, omega_d, phase0, trig[g])


@njit(cache=True, fastmath=True, error_model="numpy")
def _contact_forces(trig, u, w, mech, dprof, cb, sb, dcb, dsb, balls, fx, fy):
    """Sum eq. 7 over the balls for n particles; u, w (n,) are x_s - x_p, y_s - y_p in m.

    ``trig`` is (G, 6): G = 1 when every particle's cage turns at one speed, G = n when each
    particle has its own (particle p in row p). With one group the ball rotations (eq. 8) are
    shared by every particle and ``_contact_forces_shared`` does the sum; with n groups they are
    rotated inline, per particle, and the short loop over the balls is a reduction that
    vectorises whatever the batch size.

    ``dcb, dsb`` (n_b,) are cos/sin of the ball angles (``cb, sb``) as the defect sees them, in
    psi_j = psi_0 + angle_j: times a mask, 1 for a ball the defect acts on and 0 for one it never
    meets (every ball but ball 0 for a ball defect, ``_prepare``). A masked ball has sin psi_j =
    sin(span - psi_j) = 0, so its profile ``min(peak, A sin psi, ...)`` is 0 exactly: one ball is
    singled out without a branch or any extra arithmetic, and a race defect (mask of ones, so
    dcb, dsb equal cb, sb) runs the same operations as without the mask.
    """
    nb = cb.shape[0]
    n = u.shape[0]
    if trig.shape[0] == 1:
        _contact_forces_shared(trig, u, w, mech, dprof, cb, sb, dcb, dsb, balls, fx, fy)
        return
    for p in range(n):
        up, wp = u[p], w[p]
        slope, peak, sspan, cspan = dprof[1, p], dprof[2, p], dprof[3, p], dprof[4, p]
        clearance = mech[10, p]
        cc, sc, cbase, sbase = trig[p, 0], trig[p, 1], trig[p, 2], trig[p, 3]
        sx = 0.0
        sy = 0.0
        for j in range(nb):
            cj = cc * cb[j] - sc * sb[j]
            sj = sc * cb[j] + cc * sb[j]
            spsi = sbase * dcb[j] + cbase * dsb[j]
            cpsi = cbase * dcb[j] - sbase * dsb[j]
            s_out = sspan * cpsi - cspan * spsi
            eta = max(min(peak, slope * spsi, slope * s_out), 0.0)
            delta = max(up * cj + wp * sj - clearance - eta, 0.0)
            f = delta * math.sqrt(delta)
            sx += f * cj
            sy += f * sj
        fx[p] = mech[9, p] * sx
        fy[p] = mech[9, p] * sy


@njit(cache=True, fastmath=_NO_REASSOC, error_model="numpy")
def _contact_forces_shared(trig, u, w, mech, dprof, cb, sb, dcb, dsb, balls, fx, fy):
    """``_contact_forces`` when every particle's cage turns at one speed (``trig`` is (1, 6)).

    The ball rotations (eq. 8) are computed once for the batch into ``balls`` (4, n_b). The loop
    runs over balls outside and particles inside, a contiguous loop over the field-major rows
    that vectorises across particles. A ball that no particle of the batch can touch (its
    approach ``u cos theta + w sin theta``, bounded over the batch, short of the smallest
    clearance) is skipped: its term in eq. 7 is exactly zero, since ``eta >= 0`` only deepens
    the gap. Only the balls in or near the load zone are evaluated, a third of them at
    PRONOSTIA's load, and every particle still sums its balls in the same order.
    """
    nb = cb.shape[0]
    n = u.shape[0]
    cc, sc, cbase, sbase = trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3]
    for j in range(nb):
        balls[0, j] = cc * cb[j] - sc * sb[j]  # cos theta_j
        balls[1, j] = sc * cb[j] + cc * sb[j]  # sin theta_j
        balls[2, j] = sbase * dcb[j] + cbase * dsb[j]  # sin psi_j
        balls[3, j] = cbase * dcb[j] - sbase * dsb[j]  # cos psi_j
    u_abs = 0.0
    w_hi = -np.inf
    w_lo = np.inf
    gap = np.inf
    widest = 0
    for p in range(n):
        u_abs = max(u_abs, abs(u[p]))
        w_hi = max(w_hi, w[p])
        w_lo = min(w_lo, w[p])
        gap = min(gap, mech[10, p])
        if dprof[0, p] > dprof[0, widest]:
            widest = p
        fx[p] = 0.0
        fy[p] = 0.0
    for j in range(nb):
        cj = balls[0, j]
        sj = balls[1, j]
        reach = u_abs * abs(cj) + (w_hi * sj if sj > 0.0 else w_lo * sj)
        if reach <= gap:
            continue
        spsi = balls[2, j]
        cpsi = balls[3, j]
        # eta > 0 only for psi in (0, span): a ball outside the widest defect of the batch
        # sees none (a masked ball has sin psi = 0).
        if spsi > 0.0 and dprof[3, widest] * cpsi - dprof[4, widest] * spsi > 0.0:
            for p in range(n):
                s_out = dprof[3, p] * cpsi - dprof[4, p] * spsi  # sin(span - psi)
                eta = max(min(dprof[2, p], dprof[1, p] * spsi, dprof[1, p] * s_out), 0.0)
                delta = max(u[p] * cj + w[p] * sj - mech[10, p] - eta, 0.0)
                f = delta * math.sqrt(delta)
                fx[p] += f * cj
                fy[p] += f * sj
        else:
            for p in range(n):
                delta = max(u[p] * cj + w[p] * sj - mech[10, p], 0.0)
                f = delta * math.sqrt(delta)
                fx[p] += f * cj
                fy[p] += f * sj
    for p in range(n):
        fx[p] *= mech[9, p]
        fy[p] *= mech[9, p]


@njit(cache=True, fastmath=_NO_REASSOC, error_model="numpy")
def _rhs(trig, y, dy, mech, inv_mass, load, ref, dprof, omega_s, cb, sb, dcb, dsb, balls, u, w, fx, fy):
    """Eq. 6 for n particles: y, dy are (10, n); ref (2, n) is the shaft spring's rest position.

    balls (4, n_b) and u, w, fx, fy (n,) are work buffers: the integration loop allocates
    nothing. The shaft angle (trig columns 4, 5) is the same in every cage-speed group.
    """
    n = y.shape[1]
    for p in range(n):
        u[p] = y[0, p] - y[2, p]
        w[p] = y[1, p] - y[3, p]
    _contact_forces(trig, u, w, mech, dprof, cb, sb, dcb, dsb, balls, fx, fy)
    # Unbalance force m_s e omega_s^2 (cos, sin of the shaft angle), divided by m_s.
    ce = trig[0, 4] * omega_s * omega_s
    se = trig[0, 5] * omega_s * omega_s
    # One loop per equation: each reads few rows, so LLVM vectorises it across particles (one
    # loop over all ten rows needs more runtime alias checks than it will emit, and runs scalar).
    for i in range(5):
        for p in range(n):
            dy[i, p] = y[5 + i, p]
    for p in range(n):
        dy[5, p] = (-mech[6, p] * y[5, p] - mech[3, p] * (y[0, p] - ref[0, p]) - fx[p]) * inv_mass[0, p] + mech[11, p] * ce
    for p in range(n):
        dy[6, p] = (-mech[6, p] * y[6, p] - mech[3, p] * (y[1, p] - ref[1, p]) - fy[p] + load[p]) * inv_mass[0, p] + (
            GRAVITY + mech[11, p] * se
        )
    for p in range(n):
        dy[7, p] = (-mech[7, p] * y[7, p] - mech[4, p] * y[2, p] + fx[p]) * inv_mass[1, p]
    for p in range(n):
        # Pedestal: its spring and damper, the contact force, and the resonator's reaction.
        dy[8, p] = (
            -mech[7, p] * y[8, p] - mech[4, p] * y[3, p] + fy[p]
            + mech[8, p] * (y[9, p] - y[8, p]) + mech[5, p] * (y[4, p] - y[3, p])
        ) * inv_mass[1, p] + GRAVITY
    for p in range(n):
        dy[9, p] = (-mech[8, p] * (y[9, p] - y[8, p]) - mech[5, p] * (y[4, p] - y[3, p])) * inv_mass[2, p]


@njit(cache=True)
def _static_equilibrium(mech_p, load_p, dprof_p, omega_s, omega_c, gain_d, omega_d, phase0, cb, sb, dcb, dsb):
    """Relative displacement (u, w) at which the balls carry load_p + m_s g, by damped Newton."""
    K = mech_p[9]
    cr = mech_p[10]
    target = load_p + mech_p[0] * GRAVITY
    nb = cb.shape[0]
    mech1 = mech_p.reshape(-1, 1)
    dprof1 = dprof_p.reshape(-1, 1)
    trig = np.empty((1, 6))  # at t = 0 the angles do not depend on the speeds
    _angles(0.0, omega_s, omega_c, gain_d, omega_d, phase0, trig[0])
    balls = np.empty((4, nb))
    fx = np.zeros(1)
    fy = np.zeros(1)
    u = np.zeros(1)
    w = np.zeros(1)
    step0 = (target / (K * 0.25 * nb)) ** (2.0 / 3.0)
    w[0] = cr + step0
    for _ in range(200):
        _contact_forces(trig, u, w, mech1, dprof1, cb, sb, dcb, dsb, balls, fx, fy)
        rx = fx[0]
        ry = fy[0] - target
        if abs(rx) < 1e-9 * target and abs(ry) < 1e-9 * target:
            return u[0], w[0], True
        # Jacobian of eq. 7 with the defect profile held fixed; balls at their t = 0 angles.
        jxx = 0.0
        jxy = 0.0
        jyy = 0.0
        for j in range(nb):
            delta = u[0] * cb[j] + w[0] * sb[j] - cr
            if delta > 0.0:
                kk = 1.5 * K * math.sqrt(delta)
                jxx += kk * cb[j] * cb[j]
                jxy += kk * cb[j] * sb[j]
                jyy += kk * sb[j] * sb[j]
        det = jxx * jyy - jxy * jxy
        if det <= 0.0 or jyy <= 0.0:
            w[0] += 0.5 * step0
            continue
        u[0] -= (jyy * rx - jxy * ry) / det
        w[0] -= (-jxy * rx + jxx * ry) / det
    return u[0], w[0], False


@njit(cache=True, fastmath=_NO_REASSOC, error_model="numpy")
def _integrate_chunk(y, mech, load, ref, dprof, omega_s, omega_c, gain_d, omega_d, phase0, cb, sb, dcb, dsb, h, substeps, n_settle, v_state, out):
    """RK4 over one chunk of particles; writes accelerations in g to out (n, 2, n_samples).

    ``omega_c`` (G,) holds one cage speed (G = 1) or one per particle of the chunk (G = n).
    ``v_state`` is the state whose derivative the vertical channel reads (9: resonator, 8: pedestal).
    """
    n = y.shape[1]
    k1 = np.empty_like(y)
    k2 = np.empty_like(y)
    k3 = np.empty_like(y)
    k4 = np.empty_like(y)
    tmp = np.empty_like(y)
    u = np.empty(n)
    w = np.empty(n)
    fx = np.empty(n)
    fy = np.empty(n)
    n_groups = omega_c.shape[0]
    balls = np.empty((4, cb.shape[0]))
    inv_mass = 1.0 / mech[:3]
    # Flat views make each RK4 combination one contiguous loop over all states and particles.
    yf, k1f, k2f, k3f, k4f, tmpf = y.ravel(), k1.ravel(), k2.ravel(), k3.ravel(), k4.ravel(), tmp.ravel()
    m = yf.shape[0]
    trig_now = np.empty((n_groups, 6))
    trig_half = np.empty((n_groups, 6))
    trig_next = np.empty((n_groups, 6))
    # Stage times t, t + h/2 (twice), t + h: the angles advance by rotation through h/2, and are
    # evaluated afresh once per output sample so rounding cannot accumulate.
    rot = np.empty((n_groups, 6))
    _group_angles(0.5 * h, omega_s, omega_c, gain_d, omega_d, 0.0, rot)
    n_samples = out.shape[2]
    total = (n_settle + n_samples) * substeps
    for step in range(total):
        if step % substeps == 0:
            _group_angles(step * h, omega_s, omega_c, gain_d, omega_d, phase0, trig_now)
        _rotate(trig_now, rot, trig_half)
        _rotate(trig_half, rot, trig_next)
        _rhs(trig_now, y, k1, mech, inv_mass, load, ref, dprof, omega_s, cb, sb, dcb, dsb, balls, u, w, fx, fy)
        sample = step // substeps - n_settle
        if sample >= 0 and step % substeps == 0:
            for p in range(n):
                out[p, 0, sample] = k1[7, p] / GRAVITY
                out[p, 1, sample] = k1[v_state, p] / GRAVITY
        for i in range(m):
            tmpf[i] = yf[i] + 0.5 * h * k1f[i]
        _rhs(trig_half, tmp, k2, mech, inv_mass, load, ref, dprof, omega_s, cb, sb, dcb, dsb, balls, u, w, fx, fy)
        for i in range(m):
            tmpf[i] = yf[i] + 0.5 * h * k2f[i]
        _rhs(trig_half, tmp, k3, mech, inv_mass, load, ref, dprof, omega_s, cb, sb, dcb, dsb, balls, u, w, fx, fy)
        for i in range(m):
            tmpf[i] = yf[i] + h * k3f[i]
        _rhs(trig_next, tmp, k4, mech, inv_mass, load, ref, dprof, omega_s, cb, sb, dcb, dsb, balls, u, w, fx, fy)
        for i in range(m):
            yf[i] += h / 6.0 * (k1f[i] + 2.0 * k2f[i] + 2.0 * k3f[i] + k4f[i])
        trig_now[:, :] = trig_next


@njit(cache=True, parallel=True)
def _simulate_kernel(y0, mech, load, ref, dprof, omega_s, omega_c, gain_d, omega_d, phase0, cb, sb, dcb, dsb, h, substeps, n_settle, n_samples, n_chunks, v_state):
    """Split the particles into n_chunks contiguous blocks, one thread each (field-major inputs).

    ``omega_c`` is (1,) (shared cage speed) or (n,) (one per particle, split with the chunks).
    """
    n = y0.shape[1]
    per_particle = omega_c.shape[0] > 1
    out = np.empty((n, 2, n_samples))
    bounds = np.linspace(0, n, n_chunks + 1).astype(np.int64)
    for c in prange(n_chunks):
        lo = bounds[c]
        hi = bounds[c + 1]
        part = np.empty((hi - lo, 2, n_samples))
        oc = omega_c[lo:hi].copy() if per_particle else omega_c.copy()
        _integrate_chunk(
            y0[:, lo:hi].copy(), mech[:, lo:hi].copy(), load[lo:hi].copy(), ref[:, lo:hi].copy(),
            dprof[:, lo:hi].copy(), omega_s, oc, gain_d, omega_d, phase0, cb, sb, dcb, dsb, h, substeps, n_settle,
            v_state, part,
        )
        out[lo:hi] = part
    return out


def _kinematics(geometry: BearingGeometry, rpm: float, location: str) -> tuple[float, float, float, float]:
    """Shaft and cage angular speeds (rad/s, eq. 9), the defect's gain on the cage angle and
    its angular speed (rad/s): ball 0's psi advances at ``gain omega_c - omega_d``.

    A race defect has gain 1 and the race's speed (the shaft's for the inner race). A ball defect
    has gain 2 BSF / FTF = 2 (1 + d cos a / D_m) D_m / d and speed 0: psi is twice ball 0's spin
    angle relative to the cage, which rolls on the outer race, so a cage slower by a factor
    (slip) lowers 2 x BSF by the same factor.
    """
    omega_s = 2.0 * math.pi * rpm / 60.0
    ratio = geometry.diameter_ratio
    omega_c = 0.5 * (1.0 - ratio) * omega_s  # eq. 9
    if location == "ball":
        return omega_s, omega_c, 2.0 * (1.0 + ratio) * geometry.pitch_diameter / geometry.ball_diameter, 0.0
    return omega_s, omega_c, 1.0, omega_s if location == "inner" else 0.0


def _default_defect_angle(geometry: BearingGeometry, span: float) -> float:
    # Centre the defect on the load zone (theta = pi/2) so an outer-race defect is always loaded.
    # The same angle puts a ball defect's first contact (its centre) at t = 1 / (8 BSF), a quarter
    # of the impact period, rather than at t = 0, where the integration starts.
    return 0.5 * math.pi - 0.5 * span


def default_defect_angle(geometry: BearingGeometry, location: str, stage, width_m, depth_m) -> float:
    """The ``defect_angle_rad`` that ``simulate_batch`` picks by default for this batch: the
    largest defect centred on the load zone (for a ball defect: on the phase pi/2, see
    ``Defect``). Pass it to each part of a batch simulated in parts to get the numbers of the
    whole batch."""
    width = np.atleast_1d(np.asarray(width_m, dtype=float))
    depth = np.broadcast_to(np.atleast_1d(np.asarray(depth_m, dtype=float)), width.shape)
    stage_arr = np.broadcast_to(np.asarray(stage), width.shape)
    span = float(np.max(defect_profile(geometry, location, stage_arr, width, depth)[:, 0])) if width.size else 0.0
    return _default_defect_angle(geometry, span)


def _check_positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise SimulationError(f"{name} must be a positive finite number, was {value!r}")
    return float(value)


@dataclass(frozen=True)
class _Prepared:
    """Kernel inputs: y0 (10, n), mech (12, n), load (n,), ref (2, n), dprof (5, n).

    ``omega`` is (shaft rad/s, cage of eq. 9 rad/s, defect gain on the cage angle, defect rad/s),
    see ``_kinematics``; ``omega_cage`` the cage speeds the kernel runs, (1,) or (n,) rad/s
    (``cage_speed_factor`` times eq. 9). ``cb, sb`` (n_b,) are cos/sin of the ball angles
    2 pi j / n_b; ``dcb, dsb`` the same times 1 for each ball the defect acts on (every ball for
    a race defect, ball 0 for a ball defect) and 0 for the others, see ``_contact_forces``.
    """

    y0: np.ndarray
    mech: np.ndarray
    load: np.ndarray
    ref: np.ndarray
    dprof: np.ndarray
    omega: tuple[float, float, float, float]
    phase0: float
    cb: np.ndarray
    sb: np.ndarray
    dcb: np.ndarray
    dsb: np.ndarray
    omega_cage: np.ndarray | None = None


def _prepare(
    geometry: BearingGeometry,
    *,
    rpm: float,
    load_n: float,
    location: str,
    stage,
    width_m,
    depth_m,
    mech_overrides: dict | None,
    load_share: float,
    defect_angle_rad: float | None,
    cage_speed_factor=None,
) -> _Prepared:
    _check_positive("rpm", rpm)
    _check_positive("load_n", load_n)
    if location not in ("none", "outer", "inner", "ball"):
        raise SimulationError(f"defect location must be 'none', 'outer', 'inner' or 'ball', was {location!r}")
    width = np.atleast_1d(np.asarray(width_m, dtype=float))
    depth = np.atleast_1d(np.asarray(depth_m, dtype=float))
    factor = None if cage_speed_factor is None else np.atleast_1d(np.asarray(cage_speed_factor, dtype=float))
    # The batch size is set by whichever per-particle input is an array (defect, model, cage speed).
    shape = np.broadcast_shapes(
        width.shape, depth.shape, *(np.shape(v) for v in (mech_overrides or {}).values()),
        *(() if factor is None else (factor.shape,)),
    )
    width, depth = np.broadcast_to(width, shape), np.broadcast_to(depth, shape)
    if not (np.all(np.isfinite(width)) and np.all(np.isfinite(depth))):
        raise SimulationError("defect width and depth must be finite")
    if np.any(width < 0) or np.any(depth < 0):
        raise SimulationError("defect width and depth must be >= 0 (m)")
    stage_arr = np.broadcast_to(np.asarray(stage), width.shape)
    if stage_arr.dtype.kind in "US" and not np.all(np.isin(stage_arr, ("crack", "spall"))):
        raise SimulationError(f"stage must be 'crack' or 'spall', got {sorted(set(stage_arr.tolist()))}")
    if location != "none":
        _validate_spall_width(geometry, location, width)
    n = width.shape[0]
    mech = mech_matrix(geometry, n, mech_overrides)
    dprof = defect_profile(geometry, location, stage_arr, width, depth)
    omega = _kinematics(geometry, rpm, location)
    if factor is None:
        omega_cage = np.array([omega[1]])
    else:
        if not (np.all(np.isfinite(factor)) and np.all(factor > 0) and np.all(factor < 2)):
            raise SimulationError(
                f"cage_speed_factor must lie in (0, 2) (1 = the cage speed of eq. 9), got "
                f"{float(np.min(factor)):g}..{float(np.max(factor)):g}"
            )
        omega_cage = omega[1] * (np.broadcast_to(factor, (n,)).copy() if factor.size > 1 else factor.copy())
    span_ref = float(np.max(dprof[:, 0])) if n else 0.0
    phase0 = _default_defect_angle(geometry, span_ref) if defect_angle_rad is None else float(defect_angle_rad)
    angles = 2.0 * math.pi * np.arange(geometry.n_balls) / geometry.n_balls
    cb, sb = np.cos(angles), np.sin(angles)
    # A ball defect rides on ball 0 alone; a race defect meets every ball.
    mask = np.ones(geometry.n_balls)
    if location == "ball":
        mask[1:] = 0.0
    dcb, dsb = mask * cb, mask * sb
    load = np.full(n, load_n * load_share)
    y0 = np.zeros((N_STATES, n))
    ref = np.zeros((2, n))
    for p in range(n):
        u, w, ok = _static_equilibrium(mech[p], load[p], dprof[p], *omega, phase0, cb, sb, dcb, dsb)
        if not ok:
            raise SimulationError(f"no static equilibrium found for particle {p} (load {load[p]:.0f} N)")
        # Pedestal carries its weight plus the contact force; the resonator sits on the pedestal.
        y_p = (mech[p, 1] * GRAVITY + load[p] + mech[p, 0] * GRAVITY) / mech[p, 4]
        y0[:, p] = (u, y_p + w, 0.0, y_p, y_p, 0, 0, 0, 0, 0)
        ref[:, p] = (u, y_p + w)
    # Field-major copies for the kernel (see _contact_forces).
    return _Prepared(
        y0, np.ascontiguousarray(mech.T), load, ref, np.ascontiguousarray(dprof.T), omega, phase0, cb, sb, dcb, dsb,
        omega_cage,
    )


def simulate_batch(
    geometry: BearingGeometry,
    *,
    rpm: float,
    load_n: float,
    location: str = "none",
    stage="spall",
    width_m=0.0,
    depth_m=0.0,
    n_samples: int = 2560,
    fs_hz: float = 25600.0,
    substeps: int = DEFAULT_SUBSTEPS,
    settle_s: float = 0.02,
    mech_overrides: dict[str, np.ndarray] | None = None,
    load_share: float = 1.0,
    defect_angle_rad: float | None = None,
    n_threads: int | None = None,
    cage_speed_factor=None,
    sensor: str = "paper",
) -> np.ndarray:
    """Simulate a batch of bearings that share speed, load and defect location.

    Args:
        geometry: catalogued bearing (``probrul.bearings``).
        rpm: shaft speed (rev/min). load_n: radial load on the shaft (N).
        location: "none", "outer", "inner" (race defects) or "ball" (a defect on one rolling
            element: impacts at 2 x BSF, loaded once per cage turn; module docstring).
        stage: "crack"/"spall", scalar or (n,) array (one per particle).
        width_m, depth_m: (n,) defect width L and depth h in m (scalars broadcast).
        n_samples: output samples per particle, at ``fs_hz``.
        substeps: RK4 steps per output sample.
        settle_s: initial transient discarded (s).
        mech_overrides: per-particle Table III values, see ``mech_matrix``.
        load_share: fraction of ``load_n`` the tested bearing carries.
        defect_angle_rad: leading edge of the defect at t = 0 (see ``Defect.angle_rad``);
            default centred on the load zone.
        cage_speed_factor: None (the cage turns at the speed of eq. 9), or a scalar or (n,) array
            in (0, 2) multiplying it: ``1 - s`` for a rolling-element slip ratio s, which lowers
            BPFO, BSF and FTF by the factor and moves BPFI towards the shaft rate.
        sensor: "paper" reads the vertical channel on the unit resonator (y_r), the paper's
            stand-in for the housing; "pedestal" reads it on the pedestal (y_p), the input that
            a learned rig path (``probrul.models.rig``) carries to the sensor in its stead.

    Returns:
        (n, 2, n_samples) float64 acceleration in g; channel 0 horizontal (x_p), 1 vertical
        (y_r, or y_p for ``sensor="pedestal"``).
    """
    if sensor not in SENSORS:
        raise SimulationError(f"sensor must be one of {tuple(SENSORS)}, was {sensor!r}")
    _check_positive("fs_hz", fs_hz)
    if int(substeps) != substeps or substeps < 1:
        raise SimulationError(f"substeps must be a positive integer, was {substeps!r}")
    if int(n_samples) != n_samples or n_samples < 1:
        raise SimulationError(f"n_samples must be a positive integer, was {n_samples!r}")
    if not (math.isfinite(settle_s) and settle_s >= 0):
        raise SimulationError(f"settle_s must be >= 0, was {settle_s!r}")
    prep = _prepare(
        geometry,
        rpm=rpm,
        load_n=load_n,
        location=location,
        stage=stage,
        width_m=width_m,
        depth_m=depth_m,
        mech_overrides=mech_overrides,
        load_share=load_share,
        defect_angle_rad=defect_angle_rad,
        cage_speed_factor=cage_speed_factor,
    )
    n = prep.y0.shape[1]
    threads = numba.get_num_threads() if n_threads is None else int(n_threads)
    n_chunks = max(1, min(n, threads))
    h = 1.0 / (fs_hz * substeps)
    omega_s, _, gain_d, omega_d = prep.omega
    out = _simulate_kernel(
        prep.y0, prep.mech, prep.load, prep.ref, prep.dprof, omega_s, prep.omega_cage, gain_d, omega_d, prep.phase0,
        prep.cb, prep.sb, prep.dcb, prep.dsb, h, int(substeps), int(round(settle_s * fs_hz)), int(n_samples), n_chunks,
        SENSORS[sensor],
    )
    if not np.all(np.isfinite(out)):
        bad = np.unique(np.nonzero(~np.isfinite(out))[0])
        raise SimulationError(f"non-finite acceleration for particles {bad[:10].tolist()}; reduce the step (substeps)")
    return out


def simulate_bearing(
    geometry: BearingGeometry,
    *,
    rpm: float,
    load_n: float,
    defect: Defect = Defect(),
    duration_s: float = 0.1,
    fs_hz: float = 25600.0,
    **kwargs,
) -> np.ndarray:
    """Simulate one bearing for ``duration_s``; returns (2, n_samples) acceleration in g.

    Keyword arguments go to ``simulate_batch`` (substeps, settle_s, mech_overrides, ...).
    """
    _check_positive("duration_s", duration_s)
    return simulate_batch(
        geometry,
        rpm=rpm,
        load_n=load_n,
        location=defect.location,
        stage=defect.stage,
        width_m=defect.width_m,
        depth_m=defect.depth_m,
        n_samples=int(round(duration_s * fs_hz)),
        fs_hz=fs_hz,
        defect_angle_rad=defect.angle_rad,
        **kwargs,
    )[0]


def static_contact_forces(
    geometry: BearingGeometry, *, rpm: float, load_n: float, defect: Defect = Defect(), load_share: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Ball angles (rad) and Hertzian contact loads (N) at the static equilibrium at t = 0.

    Their vector sum balances the tested bearing's share of the load plus the shaft weight.
    """
    prep = _prepare(
        geometry, rpm=rpm, load_n=load_n, location=defect.location, stage=defect.stage,
        width_m=defect.width_m, depth_m=defect.depth_m, mech_overrides=None, load_share=load_share,
        defect_angle_rad=defect.angle_rad,
    )
    u, w = prep.y0[0, 0] - prep.y0[2, 0], prep.y0[1, 0] - prep.y0[3, 0]
    angles = np.arctan2(prep.sb, prep.cb)
    delta = np.maximum(u * prep.cb + w * prep.sb - prep.mech[10, 0], 0.0)
    return angles, prep.mech[9, 0] * delta**1.5


def rhs_single(prep: _Prepared):
    """f(t, y) of eq. 6 for the first particle, for reference integrators such as solve_ivp."""
    mech, load, ref, dprof = prep.mech[:, :1].copy(), prep.load[:1], prep.ref[:, :1].copy(), prep.dprof[:, :1].copy()
    bufs = [np.empty(1) for _ in range(4)]
    trig = np.empty((1, 6))
    balls = np.empty((4, prep.cb.shape[0]))
    inv_mass = 1.0 / mech[:3]
    omega_c = prep.omega[1] if prep.omega_cage is None else float(prep.omega_cage[0])

    def f(t, y):
        dy = np.empty((N_STATES, 1))
        _angles(t, prep.omega[0], omega_c, prep.omega[2], prep.omega[3], prep.phase0, trig[0])
        _rhs(trig, y.reshape(N_STATES, 1), dy, mech, inv_mass, load, ref, dprof, prep.omega[0], prep.cb, prep.sb,
             prep.dcb, prep.dsb, balls, *bufs)
        return dy[:, 0]

    return f
