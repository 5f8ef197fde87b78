"""probrul: probabilistic, physics-informed remaining-useful-life prediction of rolling bearings.

Implements and extends "A Calibration-Based Hybrid Transfer Learning Framework for RUL
Prediction of Rolling Bearing Across Different Machines" (the paper in ``shared/paper.txt``):
a 5-DOF bearing dynamic model (eqs. 6-13), particle-filter calibration of damage states
(eqs. 14-16, Algorithm 1) and a physics-informed Bayesian dual network (eqs. 17-28).
"""

__version__ = "0.1.0"

import os as _os

# A batch of snapshots passes, in turn, through numba's OpenMP threads, OpenBLAS's and the FFT's.
# By default an idle OpenMP thread spins, and an OpenBLAS one spins for 2^28 cycles (~0.1 s,
# about one whole calibration update), so each pool took the second core from the next: on 2
# cores, a criticism fit ran 1.4x slower. These settings are read when the libraries load, so
# they hold where probrul is imported before numpy; a user's own values win.
for _name, _value in (("OMP_WAIT_POLICY", "PASSIVE"), ("OPENBLAS_THREAD_TIMEOUT", "4")):
    _os.environ.setdefault(_name, _value)
