"""Running a computation in a child process, for callers that must outlive it.

Clarabel (the SDP solver inside Drake) can abort the whole process on a numerical failure
(a Rust panic in its PSD cone). ``verify`` must report that as a failed requirement, not die
with it: :func:`in_child` runs the certificate in a spawned process and turns its abort, or a
run past ``timeout``, into a RuntimeError.
"""

from __future__ import annotations

__all__ = ["in_child"]


def in_child(function, *args, timeout: float = 600.0, what: str = "the computation", **kwargs):
    """``function(*args, **kwargs)`` in a spawned child process (arguments and result
    pickled); RuntimeError when the child dies or takes more than ``timeout`` seconds."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures import TimeoutError as FutureTimeout
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    try:
        future = pool.submit(function, *args, **kwargs)
        return future.result(timeout=timeout)
    except BrokenProcessPool as err:
        raise RuntimeError(f"{what}: the solver aborted its process") from err
    except FutureTimeout as err:
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        raise RuntimeError(f"{what}: took over {timeout:g} s") from err
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
