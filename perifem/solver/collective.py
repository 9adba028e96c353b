"""Work done on rank 0 and shared, with its errors shared too.

A scene error raised on rank 0 alone (a packing that does not fit, a mesh that fails) would leave
the other ranks waiting in the broadcast forever; :func:`on_root` broadcasts the exception
instead and every rank raises it, so ``mpirun`` runs fail as fast and as clearly as serial ones.
"""
from __future__ import annotations

from typing import Any, Callable

from mpi4py import MPI

__all__ = ["on_root"]


def on_root(comm: MPI.Comm, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` on rank 0, its result broadcast to every rank (collective).

    Raises
    ------
    Exception
        What ``fn`` raised on rank 0, raised on every rank (the same type when it can be rebuilt
        from its message, else RuntimeError naming it).
    """
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn(*args, **kwargs)
        except Exception as err:  # shared with the other ranks, then re-raised below
            error = err
            if comm.size == 1:
                raise
    if comm.size == 1:
        return result
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise error
    return result
