"""One BLAS thread for the solver's many small matrix products.

OpenBLAS hands even (2, 2) and (8192, 4) products to its thread pool, whose threads spin
waiting for work: on a 2-core machine that made lqtrack.solve several times slower (issue
16; benchmarks/bench_peers.py runs in the default environment). The solver's work is
thousands of such products, never one large one, so it runs with the pool at one thread and
restores the caller's setting afterwards.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

_controller = None


def one_blas_thread() -> AbstractContextManager:
    """Context manager: every loaded BLAS (numpy's and scipy's) at one thread inside."""
    global _controller
    if _controller is None:
        import scipy.linalg  # noqa: F401  (scipy's own BLAS must be loaded to be controlled)
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()  # scans the loaded libraries once (~1 ms)
    return _controller.limit(limits=1, user_api="blas")
