"""Shaft lines located from a whole record: start, growth, 2x ratio and horizontal share of a
line that grows over a healthy one, nothing where the lines stay put or cannot be parted."""

import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.data.record import BearingRecord
from probrul.inference.criticism import CriticismConfig, _located_shaft_priors
from probrul.inference.shaft_lines import located_shaft_lines
from probrul.models.extensions import get_variant
from probrul.models.priors import prior_bounds, resolve_priors

FS, N, RPM = 25600.0, 2560, 1800.0
TRUTH = dict(start_1x_g=0.005, growth_per_min=0.08, ratio_2x=0.4, gain_h=0.6)


def _record(growth: float, rpm: float = RPM, seed: int = 0, from_min: float = 0.0,
            start_g: float = TRUTH["start_1x_g"]) -> BearingRecord:
    """60 one-minute snapshots of 0.3 g white noise and a steady 0.01 g healthy 1x line, plus a
    1x and 2x line that starts at ``start_g`` (5 mg) and grows by ``growth`` per minute (phases drawn anew
    each snapshot; the horizontal sensor reads 0.6 of it, in quadrature), from ``from_min`` on."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) / FS
    w = 2 * np.pi * rpm / 60.0
    t_min = np.arange(60.0)
    h, v = 0.3 * rng.standard_normal((2, 60, N))
    for k, minute in enumerate(t_min):
        v[k] += 0.01 * np.sin(w * t + 1.0)
        h[k] += 0.01 * np.cos(w * t + 2.0)
        a = start_g * np.exp(growth * minute) * (minute >= from_min)
        p1, p2 = rng.uniform(0, 2 * np.pi, 2)
        line = a * (np.sin(w * t + p1) + TRUTH["ratio_2x"] * np.sin(2 * w * t + p2))
        quad = a * (np.cos(w * t + p1) + TRUTH["ratio_2x"] * np.cos(2 * w * t + p2))
        v[k] += line
        h[k] += TRUTH["gain_h"] * quad
    return BearingRecord(dataset="simulated", bearing="lines", rpm=rpm, load_n=4000.0, fs_hz=FS, t_s=60.0 * t_min,
                         h=h.astype(np.float32), v=v.astype(np.float32), geometry=get_bearing("femto"))


def test_a_growing_line_is_located_where_it_starts_and_at_its_rate():
    lines = located_shaft_lines(_record(TRUTH["growth_per_min"]), baseline=10)
    assert lines is not None and lines.visible >= 30
    assert lines.growth_per_min == pytest.approx(TRUTH["growth_per_min"], rel=0.1)
    lo, hi = lines.growth_interval
    assert lo <= TRUTH["growth_per_min"] <= hi
    assert lines.start_1x_g == pytest.approx(TRUTH["start_1x_g"], rel=0.3)
    assert lines.ratio_2x == pytest.approx(TRUTH["ratio_2x"], rel=0.15)
    assert lines.gain_h == pytest.approx(TRUTH["gain_h"], rel=0.15)


def test_the_shaft_priors_hold_the_truth_and_stay_inside_the_variants_own():
    variant = get_variant("shaft_modulation")
    priors = _located_shaft_priors(_record(TRUTH["growth_per_min"]), variant, CriticismConfig())
    assert set(priors) == set(variant.sites)
    truth = {"shaft_1x_g": TRUTH["start_1x_g"], "shaft_2x_g": TRUTH["start_1x_g"] * TRUTH["ratio_2x"],
             "shaft_gain_h": TRUTH["gain_h"], "shaft_growth_per_min": TRUTH["growth_per_min"]}
    own = variant.priors((0.0, 59.0))
    for site, prior in resolve_priors(own, priors).items():
        low, high = prior_bounds(prior)
        assert low <= truth[site] <= high, site
        assert prior_bounds(own[site])[0] <= low < high <= prior_bounds(own[site])[1]


def test_no_line_is_located_where_the_lines_stay_put_or_a_snapshot_cannot_part_the_orders():
    assert located_shaft_lines(_record(0.0), baseline=10) is None  # the 5 mg line never stands out
    assert _located_shaft_priors(_record(0.0), get_variant("shaft_modulation"), CriticismConfig()) is None
    assert located_shaft_lines(_record(TRUTH["growth_per_min"], rpm=600.0), baseline=10) is None  # one revolution
    assert _located_shaft_priors(_record(TRUTH["growth_per_min"]), get_variant("slip"), CriticismConfig()) is None


def test_a_line_that_appears_late_at_full_strength_is_not_put_at_the_start(monkeypatch):
    """A 0.2 g line from minute 45 on: the late snapshots alone fit a steady line, which the
    first 45 minutes, with none, contradict. (A line there from the first snapshot is the
    rig's own, which its background already carries: nothing to locate either.)"""
    late = _record(0.0, from_min=45.0, start_g=0.2)
    assert located_shaft_lines(late, baseline=10) is None
    assert located_shaft_lines(_record(0.0, start_g=0.2), baseline=10) is None
    monkeypatch.setattr("probrul.inference.shaft_lines.MAX_UNSEEN", 1.0)  # without the rule
    wrong = located_shaft_lines(late, baseline=10)
    assert wrong is not None and wrong.start_1x_g > 0.1  # 0.2 g from minute 0
