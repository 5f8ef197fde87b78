"""Idle thread pools must not spin: probrul sets their waiting before numpy loads them."""

import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize("user", [None, "ACTIVE"])
def test_importing_probrul_first_makes_idle_threads_sleep_unless_the_user_says(user):
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OPENBLAS_THREAD_TIMEOUT")}
    if user is not None:
        env["OMP_WAIT_POLICY"] = user
    code = ("import probrul, os, sys; assert 'numpy' not in sys.modules; "
            "print(os.environ['OMP_WAIT_POLICY'], os.environ['OPENBLAS_THREAD_TIMEOUT'])")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.split()
    assert out == [user or "PASSIVE", "4"]
