"""Running computations in child processes, for callers that must outlive them.

Clarabel (the SDP solver inside Drake) can abort the whole process on a numerical failure
(a Rust panic in its PSD cone). ``verify`` must report that as a failed requirement, not die
with it: :class:`Children` runs work in spawned processes (in parallel, up to ``workers``)
and turns an abort, or a run past its timeout, into a RuntimeError.
"""

from __future__ import annotations

__all__ = ["Children", "can_have_children"]


def can_have_children() -> bool:
    """Whether this process may start child processes (a daemonic one, such as a Dask
    worker's, may not)."""
    import multiprocessing

    return not multiprocessing.current_process().daemon


class Children:
    """A pool of spawned child processes (a context manager): ``submit`` work, then take each
    ``result``; arguments and results are pickled.

    In a process that may not have children (:func:`can_have_children`: a Dask worker), the
    work runs in this process when submitted, without the isolation: an abort ends this
    process, and no timeout applies.
    """

    def __init__(self, workers: int = 1):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self._pool = (ProcessPoolExecutor(max_workers=workers,
                                          mp_context=multiprocessing.get_context("spawn"))
                      if can_have_children() else None)

    def submit(self, function, *args, **kwargs):
        if self._pool is not None:
            return self._pool.submit(function, *args, **kwargs)
        from concurrent.futures import Future

        future = Future()
        try:
            future.set_result(function(*args, **kwargs))
        except Exception as err:  # noqa: BLE001 - handed to whoever takes the result
            future.set_exception(err)
        return future

    def result(self, future, timeout: float = 600.0, what: str = "the computation"):
        """The future's result; RuntimeError when its process died or it took more than
        ``timeout`` seconds (the pool's processes are then stopped)."""
        from concurrent.futures import TimeoutError as FutureTimeout
        from concurrent.futures.process import BrokenProcessPool

        try:
            return future.result(timeout=timeout)
        except BrokenProcessPool as err:
            raise RuntimeError(f"{what}: the solver aborted its process") from err
        except FutureTimeout as err:
            self._terminate()
            raise RuntimeError(f"{what}: took over {timeout:g} s") from err

    def _terminate(self) -> None:
        if self._pool is None:
            return
        for process in list(getattr(self._pool, "_processes", None).values()
                            if getattr(self._pool, "_processes", None) else []):
            process.terminate()

    def __enter__(self) -> "Children":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is not None:  # interrupted: do not wait for the children's work
            self._terminate()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

