"""MPI helpers shared by the workflows: waiting without spinning a core."""

from __future__ import annotations

import time

__all__ = ["idle_barrier"]


def idle_barrier(comm, poll: float = 0.05) -> None:
    """A barrier that sleeps while it waits.

    MPICH's blocking barrier busy-polls a core, which would slow the rank still working
    (rank 0's serial sweep on the optimizer's mesh) on a 2-core machine.
    """
    req = comm.Ibarrier()
    while not req.Test():
        time.sleep(poll)
