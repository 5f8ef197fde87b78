"""probrul: probabilistic, physics-informed remaining-useful-life prediction of rolling bearings.

Implements and extends "A Calibration-Based Hybrid Transfer Learning Framework for RUL
Prediction of Rolling Bearing Across Different Machines" (the paper in ``shared/paper.txt``):
a 5-DOF bearing dynamic model (eqs. 6-13), particle-filter calibration of damage states
(eqs. 14-16, Algorithm 1) and a physics-informed Bayesian dual network (eqs. 17-28).
"""

__version__ = "0.1.0"
