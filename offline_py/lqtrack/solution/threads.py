"""One BLAS thread for the solver's many small matrix products.

OpenBLAS hands even (2, 2) and (8192, 4) products to its thread pool, whose threads spin
waiting for work: on a 2-core machine that made lqtrack.solve several times slower (issue
16; benchmarks/bench_peers.py runs in the default environment). The solver's work is
thousands of such products, never one large one, so it runs with the pool at one thread and
restores the caller's setting afterwards. The pool sizes are read and set through
threadpoolctl's per-library controllers directly: its general `limit` (library selection,
an object per library and call) cost ~0.15 ms, a tenth of a 200-sample solve.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

_blas = None  # threadpoolctl's controllers of the loaded BLAS libraries


class _OneThread(AbstractContextManager):
    def __enter__(self) -> _OneThread:
        global _blas
        if _blas is None:
            import scipy.linalg  # noqa: F401  (scipy's own BLAS must be loaded to be controlled)
            from threadpoolctl import ThreadpoolController

            # scans the loaded libraries once (~1 ms)
            _blas = ThreadpoolController().select(user_api="blas").lib_controllers
        # the libraries with a pool of more than one thread (None: one that cannot tell)
        self._saved = [(lib, k) for lib in _blas if (k := lib.get_num_threads()) is None or k > 1]
        for lib, _ in self._saved:
            lib.set_num_threads(1)
        return self

    def __exit__(self, *exc) -> None:
        for lib, k in self._saved:
            if k is not None:
                lib.set_num_threads(k)


def one_blas_thread() -> AbstractContextManager:
    """Context manager: every loaded BLAS (numpy's and scipy's) at one thread inside, the
    caller's pool sizes restored on the way out (nested uses leave the outer one's)."""
    return _OneThread()
