"""Compiling numba kernels, with their machine code kept between runs."""

from __future__ import annotations

from numba import njit


def compiled(fn):
    """``fn`` compiled with numba, its machine code cached when a cache folder is writable.

    numba keeps the cache in ``__pycache__`` beside the module of ``fn``, or
    else in the user's cache folder (``NUMBA_CACHE_DIR`` chooses another);
    where neither can be written, the kernels are compiled again on each run
    (the layout's take about 5 s).
    """
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # no cache locator: nowhere to keep the machine code
        return njit(nogil=True)(fn)
