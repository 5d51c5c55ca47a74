"""MPI helpers shared by the workflows: waiting without spinning a core, one BLAS per core."""

from __future__ import annotations

import os
import time

__all__ = ["idle_barrier", "limit_blas_threads", "one_blas_thread"]


def limit_blas_threads(comm) -> int:
    """Give each rank of ``comm`` its share of the node's cores for BLAS threads.

    numpy's OpenBLAS starts one thread per core in every process, so ``mpiexec -n 2`` on
    two cores would run four busy BLAS threads: the dense eliminations of the pixel
    evaluator then slow down several times. Returns the threads per rank now in force.
    """
    global _THREADS
    if _THREADS is None:  # once per process (all ranks call it alike: it is collective)
        from mpi4py import MPI
        from threadpoolctl import threadpool_limits

        local = comm.Split_type(MPI.COMM_TYPE_SHARED)
        _THREADS = max(1, (os.cpu_count() or 1) // local.size)
        local.Free()
        if comm.size > 1:
            threadpool_limits(limits=_THREADS, user_api="blas")
    return _THREADS


_THREADS: int | None = None
_CONTROLLER = None


def one_blas_thread():
    """A context in which BLAS runs on one thread.

    The pixel evaluator's dense eliminations (matrices of at most 960) run 1.6 times slower
    on two OpenBLAS threads than on one (measured: 0.196 s against 0.125 s per SH
    candidate), which a single-rank run would otherwise get.
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


def idle_barrier(comm, poll: float = 0.05) -> None:
    """A barrier that sleeps while it waits.

    MPICH's blocking barrier busy-polls a core, which would slow the rank still working
    (rank 0's serial sweep on the optimizer's mesh) on a 2-core machine.
    """
    req = comm.Ibarrier()
    while not req.Test():
        time.sleep(poll)
