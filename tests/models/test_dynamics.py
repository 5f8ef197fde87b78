"""5-DOF model (eqs. 6-13): load path, fault signatures (races and a ball), step convergence,
reference solver."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from probrul.bearings import damage_caps_um, fault_frequencies, get_bearing
from probrul.errors import SimulationError
from probrul.models import dynamics
from probrul.models.dynamics import Defect, simulate_batch, simulate_bearing, static_contact_forces
from probrul.signal import envelope_spectrum, peak_frequency

FS = 25600.0
CASES = {"femto": (1800.0, 4000.0), "xjtu": (2100.0, 12000.0)}
SPALL = dict(stage="spall", width_m=1.0e-3, depth_m=20e-6)


def _envelope(name, location, noise_g=0.0, seed=0, **defect):
    rpm, load = CASES[name]
    x = simulate_bearing(get_bearing(name), rpm=rpm, load_n=load, defect=Defect(location, **defect), duration_s=1.0)
    x = x[1] + noise_g * np.random.default_rng(seed).standard_normal(x.shape[1])
    return envelope_spectrum(x, FS, pad_to=2**17)


def _line(freqs, spec, f0, rel=0.02):
    band = (freqs > f0 * (1 - rel)) & (freqs < f0 * (1 + rel))
    return spec[band].max()


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("load_share", [1.0, 0.5])
def test_balls_carry_the_load(name, load_share):
    geometry = get_bearing(name)
    rpm, load = CASES[name]
    angles, forces = static_contact_forces(geometry, rpm=rpm, load_n=load, load_share=load_share)
    carried = load * load_share + geometry.mass_shaft * dynamics.GRAVITY
    assert np.count_nonzero(forces) >= 2
    assert np.sum(forces * np.sin(angles)) == pytest.approx(carried, rel=1e-6)
    assert abs(np.sum(forces * np.cos(angles))) < 1e-6 * carried


@pytest.mark.parametrize("name", sorted(CASES))
def test_outer_race_spall_peaks_at_bpfo_and_harmonics(name):
    freqs, spec = _envelope(name, "outer", **SPALL)
    bpfo = fault_frequencies(get_bearing(name), CASES[name][0]).bpfo
    for k in (1, 2, 3):
        assert peak_frequency(freqs, spec, k * bpfo) == pytest.approx(k * bpfo, rel=0.01)
    # The BPFO line is the strongest component below 3 x BPFO.
    low = (freqs > 5) & (freqs < 3 * bpfo * 0.98)
    assert freqs[low][np.argmax(spec[low])] == pytest.approx(bpfo, rel=0.01)


@pytest.mark.parametrize("name", sorted(CASES))
def test_inner_race_spall_peaks_at_bpfi_with_shaft_sidebands(name):
    freqs, spec = _envelope(name, "inner", **SPALL)
    ff = fault_frequencies(get_bearing(name), CASES[name][0])
    assert peak_frequency(freqs, spec, ff.bpfi, rel_window=0.05) == pytest.approx(ff.bpfi, rel=0.01)
    floor = np.median(spec[(freqs > 5) & (freqs < 1000)])
    for side in (ff.bpfi - ff.shaft, ff.bpfi + ff.shaft):
        assert peak_frequency(freqs, spec, side, rel_window=0.05) == pytest.approx(side, rel=0.01)
        assert _line(freqs, spec, side) > 20 * floor
    # The load zone modulates the impacts once per revolution.
    assert peak_frequency(freqs, spec, ff.shaft) == pytest.approx(ff.shaft, rel=0.01)


@pytest.mark.parametrize("name", sorted(CASES))
def test_ball_spall_peaks_at_twice_bsf_with_cage_sidebands(name):
    freqs, spec = _envelope(name, "ball", **SPALL)
    ff = fault_frequencies(get_bearing(name), CASES[name][0])
    floor = np.median(spec[(freqs > 5) & (freqs < 1000)])
    # Two impacts per spin, one on each race: 2 x BSF, ...
    assert peak_frequency(freqs, spec, 2 * ff.bsf, rel_window=0.05) == pytest.approx(2 * ff.bsf, rel=0.005)
    assert _line(freqs, spec, 2 * ff.bsf) > 50 * floor
    # ... alike, so no line at BSF itself, ...
    assert _line(freqs, spec, ff.bsf) < 0.1 * _line(freqs, spec, 2 * ff.bsf)
    # ... loaded only while ball 0 crosses the load zone with the cage: FTF and its sidebands.
    for side in (2 * ff.bsf - ff.ftf, 2 * ff.bsf + ff.ftf):
        assert peak_frequency(freqs, spec, side, rel_window=0.03) == pytest.approx(side, rel=0.005)
        assert _line(freqs, spec, side, rel=0.01) > 20 * floor
    assert peak_frequency(freqs, spec, ff.ftf) == pytest.approx(ff.ftf, rel=0.01)


def test_ball_defect_line_follows_the_cage_speed():
    """The ball rolls on the outer race, so slip (cage speed x 0.95) lowers 2 x BSF by 0.95."""
    geometry = get_bearing("femto")
    rpm, load = CASES["femto"]
    x = simulate_batch(geometry, rpm=rpm, load_n=load, location="ball", n_samples=25600, cage_speed_factor=0.95, **SPALL)
    freqs, spec = envelope_spectrum(x[0, 1], FS, pad_to=2**17)
    line = 0.95 * 2 * fault_frequencies(geometry, rpm).bsf
    assert peak_frequency(freqs, spec, line, rel_window=0.02) == pytest.approx(line, rel=0.005)


@pytest.mark.parametrize("name", sorted(CASES))
def test_ball_defect_width_cap(name):
    """A ball defect grows to ``damage_caps_um(..., "ball")``, which the model simulates; an eighth
    of the ball's circumference (span pi/2 of twice the spin angle) it refuses. Race caps unchanged."""
    geometry = get_bearing(name)
    rpm, load = CASES[name]
    d = geometry.ball_diameter
    assert dynamics.race_radius(geometry, "ball") == pytest.approx(d / 4)
    width_um, depth_um = damage_caps_um(geometry, "ball")
    assert width_um * 1e-6 < np.pi * d / 8 and depth_um == pytest.approx(d / 2 * 1e6)
    race = (np.pi * geometry.pitch_diameter / geometry.n_balls * 1e6, d / 2 * 1e6)
    assert damage_caps_um(geometry) == damage_caps_um(geometry, "inner") == race
    kw = dict(rpm=rpm, load_n=load, location="ball", stage="spall", depth_m=20e-6, n_samples=256)
    assert np.all(np.isfinite(simulate_batch(geometry, width_m=np.float32(width_um) * 1e-6, **kw)))
    with pytest.raises(SimulationError, match="eighth of the ball's circumference .*span 1.57 rad"):
        simulate_batch(geometry, width_m=np.pi * d / 8, **kw)


@pytest.mark.parametrize("name", sorted(CASES))
def test_healthy_bearing_has_no_fault_line(name):
    ff = fault_frequencies(get_bearing(name), CASES[name][0])
    # A healthy bearing still has the varying-compliance line at BPFO (balls passing the load
    # zone), 2-3 orders of magnitude below a spall's. At a quarter of PRONOSTIA's healthy RMS
    # (about 0.4 g) it is lost in the noise while the spall's line stands far above it.
    noise = 0.1
    f_h, s_h = _envelope(name, "none", noise_g=noise)
    f_d, s_d = _envelope(name, "outer", noise_g=noise, **SPALL)
    floor_h = np.median(s_h[(f_h > 5) & (f_h < 1000)])
    floor_d = np.median(s_d[(f_d > 5) & (f_d < 1000)])
    assert _line(f_d, s_d, ff.bpfo) > 30 * floor_d
    for f0 in (ff.bpfo, ff.bpfi):
        assert _line(f_h, s_h, f0) < 5 * floor_h
    assert _line(f_h, s_h, ff.bpfo) < 0.02 * _line(f_d, s_d, ff.bpfo)


def test_crack_signal_grows_with_width():
    geometry = get_bearing("femto")
    widths = np.array([50e-6, 100e-6, 200e-6])
    x = simulate_batch(geometry, rpm=1800, load_n=4000, location="outer", stage="crack", width_m=widths, depth_m=13e-6)
    energy = np.std(x[:, 1], axis=-1)
    assert np.all(np.diff(energy) > 0)


@pytest.mark.parametrize(
    "location,stage,width,depth",
    [("outer", "spall", 1e-3, 20e-6), ("inner", "crack", 150e-6, 5e-6), ("none", "spall", 0.0, 0.0)],
    ids=["outer-spall", "inner-crack", "healthy"],
)
@pytest.mark.parametrize("name", sorted(CASES))
def test_default_step_converged(name, location, stage, width, depth):
    """Convergence study: the error against 1/1024000 s falls with the step, and the default
    (1/102400 s) is within 0.5% while one step per sample (1/25600 s) is worse than 0.5%."""
    rpm, load = CASES[name]
    kw = dict(rpm=rpm, load_n=load, location=location, stage=stage, width_m=width, depth_m=depth, n_samples=2560)
    geometry = get_bearing(name)
    ref = simulate_batch(geometry, substeps=40, **kw)[0]
    err = {}
    for sub in (1, 2, dynamics.DEFAULT_SUBSTEPS):
        x = simulate_batch(geometry, substeps=sub, **kw)[0]
        err[sub] = np.max(np.linalg.norm(x - ref, axis=1) / np.linalg.norm(ref, axis=1))
    assert err[1] > err[2] > err[dynamics.DEFAULT_SUBSTEPS]
    assert err[1] > 0.005
    assert err[dynamics.DEFAULT_SUBSTEPS] < 0.005
    # coarse (2 steps per sample) and fine (default) agree within 1%
    assert err[2] < 0.01


@pytest.mark.parametrize("location", ["outer", "inner"])
def test_rk4_agrees_with_solve_ivp(location):
    geometry = get_bearing("femto")
    kw = dict(rpm=1800.0, load_n=4000.0, location=location, stage="spall", width_m=1e-3, depth_m=20e-6)
    n = 512  # 20 ms
    ours = simulate_batch(geometry, n_samples=n, settle_s=0.0, **kw)[0]
    prep = dynamics._prepare(geometry, mech_overrides=None, load_share=1.0, defect_angle_rad=None, **kw)
    f = dynamics.rhs_single(prep)
    t = np.arange(n) / FS
    sol = solve_ivp(f, (0, t[-1]), prep.y0[:, 0], method="DOP853", t_eval=t, rtol=1e-10, atol=1e-13, max_step=1 / FS)
    acc = np.array([f(ti, yi) for ti, yi in zip(t, sol.y.T)])
    ref = np.stack([acc[:, 7], acc[:, 9]]) / dynamics.GRAVITY
    err = np.linalg.norm(ours - ref, axis=1) / np.linalg.norm(ref, axis=1)
    assert np.all(err < 0.01), err


def test_finite_over_prior_range():
    geometry = get_bearing("femto")
    widths = np.array([0.0, 50e-6, 200e-6, 1e-3, 3e-3, 5e-3])
    depths = np.array([1.3e-6, 13e-6, 50e-6])
    w, d = (a.ravel() for a in np.meshgrid(widths, depths))
    for location in ("outer", "inner", "ball"):
        # a ball defect grows to at most 1.35 mm, just inside pi d / 8 (test_ball_defect_width_cap)
        cap = np.minimum(w, damage_caps_um(geometry, "ball")[0] * 1e-6) if location == "ball" else w
        for stage in ("crack", "spall"):
            x = simulate_batch(geometry, rpm=1800, load_n=4000, location=location, stage=stage, width_m=cap, depth_m=d,
                               n_samples=1280)
            assert np.all(np.isfinite(x))
            assert np.max(np.abs(x)) < 500.0


@pytest.mark.parametrize("location", ["outer", "inner", "ball"])
def test_batch_contact_sum_equals_every_ball_evaluated(location):
    """The batch path skips balls out of the load zone and the defect's span; evaluating every
    ball of every particle (the per-particle path, one cage-speed row each) gives the same forces."""
    geometry = get_bearing("femto")
    n = 64
    rng = np.random.default_rng(0)
    width = rng.uniform(50e-6, 1.3e-3, n)
    prep = dynamics._prepare(geometry, rpm=1800.0, load_n=4000.0, location=location, stage=rng.integers(0, 2, n) == 1,
                             width_m=width, depth_m=rng.uniform(1e-6, 40e-6, n), mech_overrides=None, load_share=1.0,
                             defect_angle_rad=None)
    # Relative displacements around the loaded state, wide enough to bring several balls in and out.
    u = prep.y0[0] - prep.y0[2] + rng.normal(0, 20e-6, n)
    w = prep.y0[1] - prep.y0[3] + rng.normal(0, 40e-6, n)
    for t in np.linspace(0.0, 0.05, 40):
        trig = np.empty((1, 6))
        dynamics._angles(t, *prep.omega[:2], *prep.omega[2:], prep.phase0, trig[0])
        forces = []
        for rows in (trig, np.repeat(trig, n, axis=0)):
            fx, fy = np.empty(n), np.empty(n)
            dynamics._contact_forces(rows, u, w, prep.mech, prep.dprof, prep.cb, prep.sb, prep.dcb, prep.dsb,
                                     np.empty((4, geometry.n_balls)), fx, fy)
            forces.append(np.stack([fx, fy]))
        np.testing.assert_allclose(forces[0], forces[1], rtol=1e-12, atol=1e-9)
        assert np.any(forces[0] != 0)


def test_a_particle_does_not_depend_on_its_batch():
    """Which balls the batch path skips depends on the batch; a particle's numbers must not."""
    geometry = get_bearing("femto")
    widths = np.linspace(100e-6, 1.3e-3, 13)
    kw = dict(rpm=1800, load_n=4000, location="outer", stage="spall", depth_m=20e-6, n_samples=256)
    # The default defect angle centres the batch's widest defect; fix it as a batch in parts must.
    kw["defect_angle_rad"] = dynamics.default_defect_angle(geometry, "outer", "spall", widths, 20e-6)
    whole = simulate_batch(geometry, width_m=widths, **kw)
    for rows in (slice(5, 6), slice(3, 11), slice(0, 2), slice(12, 13)):
        np.testing.assert_array_equal(simulate_batch(geometry, width_m=widths[rows], **kw), whole[rows])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(rpm=-1.0), "rpm"),
        (dict(load_n=float("nan")), "load_n"),
        (dict(width_m=-1e-3), ">= 0"),
        (dict(location="cage"), "location"),
        (dict(stage="dent"), "stage"),
        (dict(substeps=0), "substeps"),
        (dict(mech_overrides={"mass_ball": 1.0}), "unknown model parameter"),
        (dict(mech_overrides={"mass_shaft": -1.0}), "positive"),
        (dict(width_m=30e-3), "quarter"),
        (dict(location="ball", width_m=1.4e-3), "eighth of the ball"),
    ],
    ids=["rpm", "load", "width", "location", "stage", "substeps", "param-name", "param-sign", "too-wide",
         "ball-too-wide"],
)
def test_bad_input(kwargs, match):
    base = dict(rpm=1800.0, load_n=4000.0, location="outer", stage="spall", width_m=1e-3, depth_m=1e-5, n_samples=64)
    with pytest.raises(SimulationError, match=match):
        simulate_batch(get_bearing("femto"), **{**base, **kwargs})
