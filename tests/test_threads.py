"""Idle BLAS threads must not spin: probrul sets their waiting before numpy loads OpenBLAS."""

import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize("user", [None, "28"])
def test_importing_probrul_first_makes_idle_blas_threads_sleep_unless_the_user_says(user):
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    if user is not None:
        env["OPENBLAS_THREAD_TIMEOUT"] = user
    code = "import probrul, os, sys; assert 'numpy' not in sys.modules; print(os.environ['OPENBLAS_THREAD_TIMEOUT'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.split()
    assert out == [user or "4"]
