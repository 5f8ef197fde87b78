"""probrul: probabilistic, physics-informed remaining-useful-life prediction of rolling bearings.

Implements and extends "A Calibration-Based Hybrid Transfer Learning Framework for RUL
Prediction of Rolling Bearing Across Different Machines" (the paper in ``shared/paper.txt``):
a 5-DOF bearing dynamic model (eqs. 6-13), particle-filter calibration of damage states
(eqs. 14-16, Algorithm 1) and a physics-informed Bayesian dual network (eqs. 17-28).
"""

__version__ = "0.1.0"

import os as _os

# A batch of snapshots passes, in turn, through numba's OpenMP threads, OpenBLAS's and the FFT's.
# An idle OpenBLAS thread spins for 2^28 cycles (~0.1 s, about one whole calibration update)
# before it sleeps, so it took the second core from the pools after it: on 2 cores a criticism
# fit ran 1.3x slower. The setting is read when OpenBLAS loads, so it holds where probrul is
# imported before numpy; a user's own value wins. (OpenMP's wait policy PASSIVE would gain
# another 1.2x there, but costs the network's training 1.6x: torch's pool needs its spin.)
_os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", "4")
