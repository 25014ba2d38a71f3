"""One BLAS thread while small dense problems run.

The design and simulation of a building with a few ATMDs multiply and decompose matrices of
tens of states; OpenBLAS's threads then cost more than they save, badly so on a loaded 2-core
machine (the 3-ATMD decentralised design: 0.8 s on one thread, 9.6 s on two with other jobs
running, measured). :func:`one_blas_thread` limits BLAS to one thread with threadpoolctl when it
is installed, and does nothing otherwise.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

_CONTROLLER: list[Any] = []  # [ThreadpoolController] once made, [None] when not available


def blas_controller() -> Any:
    """The process's threadpoolctl controller (made once), or None without threadpoolctl."""
    if not _CONTROLLER:
        try:
            from threadpoolctl import ThreadpoolController

            _CONTROLLER.append(ThreadpoolController())
        except Exception:  # not installed, or no BLAS it knows: nothing to limit
            _CONTROLLER.append(None)
    return _CONTROLLER[0]


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread inside the block; the previous setting afterwards."""
    ctl = blas_controller()
    if ctl is None:
        yield
        return
    with ctl.limit(limits=1, user_api="blas"):
        yield
