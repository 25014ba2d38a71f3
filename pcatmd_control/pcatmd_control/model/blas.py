"""One BLAS thread while small dense problems run.

The design and simulation of a building with a few ATMDs multiply and decompose matrices of
tens of states; OpenBLAS's threads then cost more than they save, badly so on a loaded 2-core
machine (the 3-ATMD decentralised design: 0.8 s on one thread, 9.6 s on two with other jobs
running, measured). :func:`one_blas_thread` limits BLAS to one thread with threadpoolctl when it
is installed, and does nothing otherwise.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

_CONTROLLER: list[Any] = []  # [ThreadpoolController] once made, [None] when not available


def blas_controller() -> Any:
    """The process's threadpoolctl controller (made once), or None without threadpoolctl."""
    if not _CONTROLLER:
        try:
            import numpy  # noqa: F401 -- loads its BLAS, which the controller must see
            from threadpoolctl import ThreadpoolController

            _CONTROLLER.append(ThreadpoolController())
        except Exception:  # not installed, or no BLAS it knows: nothing to limit
            _CONTROLLER.append(None)
    return _CONTROLLER[0]


def blas_configuration() -> str:
    """The BLAS kernels this process computes with, as one line: each library's API and kernel
    architecture (threadpoolctl's ``internal_api``, ``architecture``; ``OPENBLAS_CORETYPE``
    changes the second), or the environment's ``OPENBLAS_CORETYPE`` alone
    without threadpoolctl. Two kernels round differently, so a design's last digits depend on
    this (:mod:`pcatmd_control.design.design_cache` keys on it); the thread count does not, because
    every design runs on one thread (:func:`one_blas_thread`)."""
    ctl = blas_controller()
    if ctl is None:
        return f"threadpoolctl absent; OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '')}"
    # Kernels only, deduplicated: numpy's and scipy's OpenBLAS pick the same one on a machine, and
    # scipy's is loaded only by some commands (their versions are in the code version already).
    kernels = sorted({f"{i.get('internal_api')} {i.get('architecture')}"
                      for i in ctl.info() if i.get("user_api") == "blas"})
    return "; ".join(kernels) or "no BLAS found"


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread inside the block; the previous setting afterwards."""
    ctl = blas_controller()
    if ctl is None:
        yield
        return
    with ctl.limit(limits=1, user_api="blas"):
        yield
