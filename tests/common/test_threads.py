"""Thread pools per process, set in one place (services.common.runtime.pin_threads)."""

from __future__ import annotations

import os

import cv2
import numba

from services.common import runtime


def test_pin_threads_sets_opencv_now_and_the_libraries_still_to_load(monkeypatch):
    for var in runtime._LIBRARY_THREAD_VARS:
        monkeypatch.delenv(var, raising=False)  # restored afterwards
    before = cv2.getNumThreads()
    try:
        assert runtime.pin_threads(1) == 1
        assert cv2.getNumThreads() == 1
        assert all(os.environ[v] == "1" for v in runtime._LIBRARY_THREAD_VARS if v != "NUMBA_NUM_THREADS")
        # numba is loaded here (the services import it): its pool is sized at run time, its variable
        # left as numba read it, so that a later compile does not find another value there
        assert numba.get_num_threads() == 1 and "NUMBA_NUM_THREADS" not in os.environ
        _compile_something()
    finally:
        cv2.setNumThreads(before)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def _compile_something():
    """A fresh numba function compiled now (what a module's first call does)."""
    f = numba.njit(lambda x: x + 1)
    assert f(1) == 2


def test_zero_leaves_every_pool_alone(monkeypatch):
    for var in runtime._LIBRARY_THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    before = cv2.getNumThreads()
    assert runtime.pin_threads(0) == 0
    assert cv2.getNumThreads() == before and not any(v in os.environ for v in runtime._LIBRARY_THREAD_VARS)
