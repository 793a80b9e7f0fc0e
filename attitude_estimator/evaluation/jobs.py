"""Evaluate many recordings, serially or in parallel processes, with one progress bar.

ROS-free. :func:`evaluate_all` maps :func:`~attitude_estimator.evaluation.trial.evaluate_path`
over the inputs: with ``jobs = 1`` in this process, otherwise in a pool of ``jobs`` worker
processes (``spawn``: a fresh interpreter each, nothing inherited). Each recording is
evaluated by the same function with the same arguments either way and the results come back
in input order, so the output is exactly the serial one (only the timing-based throughput
differs). The bar (samples, on a terminal only) advances as each recording finishes.

Beyond one machine the same function fans out unchanged onto a cluster engine, e.g.
``dask.bag.from_sequence(paths).map(evaluate_path, settings).compute()`` or
``ray.get([ray.remote(evaluate_path).remote(p, settings) for p in paths])``, followed by
:mod:`.report` on the list of results.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from pathlib import Path

from attitude_estimator.data.progress import progress_bar
from attitude_estimator.evaluation.trial import Settings, TrialResult, evaluate_path


def evaluate_all(paths: Sequence[Path], settings: Settings, jobs: int = 1
                 ) -> list[TrialResult]:
    """Evaluate every path (a file or bag each) under ``settings``; results in input order.

    Args:
        paths: recordings to evaluate.
        settings: the run's settings (picklable; ``settings.options.progress`` is ignored).
        jobs: worker processes (1: serial, in this process).

    Raises:
        attitude_estimator.data.recording.LoadError, PeerError: from the first recording
            that failed (the others are cancelled).
    """
    results: list[TrialResult | None] = [None] * len(paths)
    with progress_bar("evaluating", unit="sample") as bar:

        def done(k: int, result: TrialResult) -> None:
            results[k] = result
            bar.update(len(result.recording))
            bar.set_postfix_str(f"{sum(r is not None for r in results)}/{len(paths)} "
                                f"recordings", refresh=False)

        if jobs <= 1 or len(paths) <= 1:
            for k, path in enumerate(paths):
                done(k, evaluate_path(path, settings))
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(jobs, len(paths)),
                                     mp_context=context) as pool:
                futures = {pool.submit(evaluate_path, path, settings): k
                           for k, path in enumerate(paths)}
                pending = set(futures)
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_EXCEPTION)
                    for future in finished:
                        if future.exception() is not None:
                            pool.shutdown(wait=True, cancel_futures=True)
                            raise future.exception()
                        done(futures[future], future.result())
    return results
