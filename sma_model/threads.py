"""The thread counts that the project's training runs on, whatever the machine or the caller.

torch's reductions and OpenBLAS split their sums by thread, so another thread count moves a fit's
last bits (the hypotheses by up to about 1e-3 with another torch count, the ridges by about 1e-11
with another BLAS count), and EM carries such a difference on into another model. A machine of
four cores, or a program run with ``OMP_NUM_THREADS=1``, would otherwise train another kit and
report other figures. So the trackers' kit (``trackers.training``) and the training and benchmark
commands train on ``TRAINING_THREADS`` of each: every machine with the same kernels then trains the
same model. An estimator's own ``fit``, called from your code, runs on your thread counts.

Example:
    >>> import torch
    >>> with training_threads():
    ...     torch.get_num_threads()
    2
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from threadpoolctl import threadpool_limits

TRAINING_THREADS = 2
"""torch and BLAS threads for training: the count every documented kit and figure was trained with."""


@contextlib.contextmanager
def training_threads(n_threads: int = TRAINING_THREADS) -> Iterator[None]:
    """Run the block on ``n_threads`` torch threads and as many BLAS threads, then give the
    caller's counts back (also where the block raises). Usable as a decorator."""
    before = torch.get_num_threads()
    torch.set_num_threads(n_threads)
    try:
        with threadpool_limits(limits=n_threads, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(before)
