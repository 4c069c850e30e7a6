"""Batch retargeting of whole datasets on Dask distributed, with physics checks.

- :mod:`.work`: the per-file work ``retarget``, ``simulate`` and ``batch`` share (no Dask);
- :mod:`.jobs`: which recordings, where outputs go, when a job is done (content hash and settings);
- :mod:`.task`: what a worker runs, one table row per job;
- :mod:`.runner`: :func:`run_batch`, the client: a local cluster or an existing scheduler;
- :mod:`.report`: the table (Parquet, CSV) and the HTML report.

Dask, pandas and pyarrow come with the ``batch`` extra; they are imported only when a batch runs.
"""

from __future__ import annotations

__all__ = ["run_batch"]


def run_batch(*args, **kwargs):  # type: ignore[no-untyped-def]
    """See :func:`kinemimic.batch.runner.run_batch`."""
    from kinemimic.batch.runner import run_batch as _run

    return _run(*args, **kwargs)
