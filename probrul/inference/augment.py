"""Calibrated simulations as extra training inputs (Section III-C, Table VIII V2-V6) and the
parameter samples of eq. 28's physics weights, from a calibration's InferenceData (made and
cached by ``probrul.pipeline.calibrate``).

::

    posterior at the scored snapshots ──one draw per snapshot──> width, depth, stage
        (V5/V6: theta_alpha = theta_t + alpha (theta_0 - theta_t), theta_0 the first snapshot's mean)
        ──simulate_batch, one batch per bearing──+ white noise of the calibration's noise_g (eq. 15)
          (a learned rig: the calibration's own likelihood, its path and measured background)
        (V4/V6: + white noise at snr_db of each simulated snapshot's power)──> (n, 2, n_samples) in g
    posterior after FPT ──(log width, log depth, log rate of width, log rate of depth)──> physics_weights

The filter is causal (each snapshot's posterior uses data up to it), so simulating from the test
bearing's own calibration uses nothing a deployed model would not have.

Choices the paper leaves open (probrul's): the simulations use the nominal Table III model (the
calibration's T reference models of eq. 16 are perturbations around it); the rates in the
eq. 28 samples are those of each draw's current stage; the biased width and depth are kept within
the caps the calibration grows them to (one ball spacing, half a ball diameter).
"""

from __future__ import annotations


import arviz as az
import numpy as np
import torch

from probrul.bearings import damage_caps_um
from probrul.config import CalibrationConfig
from probrul.inference.calibrate import calibration_likelihood
from probrul.data.record import BearingRecord
from probrul.models.damage import CRACK, SPALL
from probrul.models.extensions import ModelVariant, get_variant

_LOG_FLOOR = 1e-3  # um or um/min: log of a zero-sized prior draw


def noise_g(idata: az.InferenceData) -> tuple[float, float]:
    """The calibration's measurement noise (g), horizontal and vertical (eq. 15)."""
    attrs = idata.posterior.attrs
    return float(attrs["noise_g_h"]), float(attrs["noise_g_v"])


def calibrated_variant(idata: az.InferenceData) -> ModelVariant:
    """The model variant a calibration ran (``[calibration] model``; "base" is eq. 14's)."""
    return get_variant(str(idata.posterior.attrs.get("config_model", "base")))


def posterior_states(idata: az.InferenceData, positions: np.ndarray) -> dict[str, np.ndarray]:
    """Draws at calibrated snapshots ``positions``: width_um, depth_um, stage (n_draws, n),
    width_rate, depth_rate (n_draws, n, 2) in um and um/min, and the extra sites and states of an
    extended model (``calibrated_variant(idata).sites`` and ``.state_sites``, (n_draws, n))."""
    post = idata.posterior
    positions = np.asarray(positions, dtype=np.int64)
    variant = calibrated_variant(idata)
    sites = ("width_um", "depth_um", "stage", "width_rate", "depth_rate", *variant.sites, *variant.state_sites)
    return {site: np.asarray(post[site].values[0])[:, positions] for site in sites}


def draw_per_snapshot(states: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One posterior draw per snapshot: each (n_draws, n, ...) array becomes (n, ...)."""
    n_draws, n = states["width_um"].shape[:2]
    pick = rng.integers(n_draws, size=n)
    return {site: values[pick, np.arange(n)] for site, values in states.items()}


def bias_states(
    states: dict[str, np.ndarray], theta_0: dict[str, float], alpha: float, record: BearingRecord
) -> dict[str, np.ndarray]:
    """V5/V6: width and depth moved to theta + alpha (theta_0 - theta), within the calibration's caps."""
    caps = dict(zip(("width_um", "depth_um"), damage_caps_um(record.geometry)))
    out = dict(states)
    for site, cap in caps.items():
        out[site] = np.clip(states[site] + alpha * (theta_0[site] - states[site]), 0.0, cap)
    return out


def first_snapshot_mean(idata: az.InferenceData) -> dict[str, float]:
    """theta_0 of V5: posterior mean width and depth (um) at the first calibrated snapshot."""
    post = idata.posterior
    return {site: float(np.mean(post[site].values[0][:, 0])) for site in ("width_um", "depth_um")}


def simulate_states(
    record: BearingRecord,
    states: dict[str, np.ndarray],
    *,
    location: str,
    noise: tuple[float, float],
    rng: np.random.Generator,
    snr_db: float | None = None,
    variant: ModelVariant | None = None,
) -> np.ndarray:
    """(n, 2, n_samples) simulated snapshots in g of one state per row, horizontal then vertical.

    ``variant`` (default the base model) simulates an extended model's race, cage speed and
    sensor path from its sites in ``states``. White noise of std ``noise`` (g, per channel) is
    added, then, with ``snr_db``, white noise of each snapshot's and channel's power /
    10^(snr_db / 10) (V4, V6).
    """
    variant = variant or get_variant("base")
    x = variant.simulate(
        record.geometry,
        {site: np.asarray(states[site], dtype=float) for site in (*variant.sites, *variant.state_sites)},
        location=location,
        rng=rng,
        fs_hz=record.fs_hz,
        rpm=record.rpm,
        load_n=record.load_n,
        stage=np.asarray(states["stage"]) == SPALL,
        width_m=np.asarray(states["width_um"], dtype=float) * 1e-6,
        depth_m=np.asarray(states["depth_um"], dtype=float) * 1e-6,
        n_samples=int(record.h.shape[1]),
    )
    x += rng.standard_normal(x.shape) * np.asarray(noise, dtype=float)[None, :, None]
    return _with_snr_noise(x, snr_db, rng)


def simulate_calibrated(
    record: BearingRecord,
    idata: az.InferenceData,
    config: CalibrationConfig,
    states: dict[str, np.ndarray],
    *,
    rng: np.random.Generator,
    snr_db: float | None = None,
) -> np.ndarray:
    """(n, 2, n_samples) simulated snapshots in g of one state per row, as the calibration
    (``idata``, run with ``config`` on ``record``) simulates them.

    On the paper's rig: :func:`simulate_states` (the nominal model, white noise of noise_g). On
    a learned rig: the calibration's own likelihood (``calibration_likelihood``): the learned path
    and response, its first ensemble member, and a measured healthy snapshot as background. Then,
    with ``snr_db``, white noise at that SNR (V4, V6).
    """
    if config.rig != "learned":
        return simulate_states(record, states, location=config.location, noise=noise_g(idata), rng=rng,
                               snr_db=snr_db, variant=calibrated_variant(idata))
    likelihood = calibration_likelihood(record, idata, config)
    state = {site: torch.as_tensor(np.asarray(values)) for site, values in states.items()}
    # the likelihood draws its noise from a stream named by a snapshot index: one from rng
    x = likelihood.simulate(state, int(rng.integers(2**31)))[:, 0]
    return _with_snr_noise(x, snr_db, rng)


def _with_snr_noise(x: np.ndarray, snr_db: float | None, rng: np.random.Generator) -> np.ndarray:
    if snr_db is not None:
        power = np.mean(x * x, axis=-1, keepdims=True)
        x = x + rng.standard_normal(x.shape) * np.sqrt(power / 10.0 ** (snr_db / 10.0))
    return x


def physics_samples(
    idata: az.InferenceData, positions: np.ndarray, rng: np.random.Generator, max_samples: int = 400
) -> np.ndarray:
    """(<= max_samples, 4) posterior samples of (log width, log depth, log width rate, log depth
    rate) pooled over ``positions`` and draws; the rates are those of each draw's stage."""
    s = posterior_states(idata, positions)
    spall = s["stage"] == SPALL
    columns = [s["width_um"], s["depth_um"]]
    for site in ("width_rate", "depth_rate"):
        columns.append(np.where(spall, s[site][..., SPALL], s[site][..., CRACK]))
    samples = np.log(np.maximum(np.stack([c.reshape(-1) for c in columns], axis=1), _LOG_FLOOR))
    if len(samples) > max_samples:
        samples = samples[rng.choice(len(samples), size=max_samples, replace=False)]
    return samples
