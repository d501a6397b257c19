"""Fleets of logs: :func:`process` maps :func:`liefuse.replay` over many MCAP logs on Dask distributed (a
``LocalCluster`` by default, or your ``Client``) and returns one table, a row per log.

Dask and fsspec are an optional extra: ``pip install 'liefuse[fleet]'``. ``client="serial"`` runs the same rows in
this process, without Dask. Each log is replayed exactly as alone (the filter has no state shared between logs), so
the table and the output files are the same whatever the engine and the number of workers.
"""

from __future__ import annotations

import os
import posixpath
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from . import _liefuse
from ._replay import is_url, replay

__all__ = ["COLUMNS", "process", "process_one", "write_csv"]

#: The table's columns, in order: those of ``liefuse replay A B ... --table FILE.csv``.
COLUMNS = (
    "log",
    "output",
    "status",
    "duration_s",
    "imu_messages",
    "mag_messages",
    "mag_paired",
    "acc_used",
    "mag_used",
    "estimates",
    "skipped",
    "reinitialised",
    "gyro_bias_x_rps",
    "gyro_bias_y_rps",
    "gyro_bias_z_rps",
    "error",
)

_INTEGERS = ("imu_messages", "mag_messages", "mag_paired", "acc_used", "mag_used", "estimates", "skipped",
             "reinitialised")
_FLOATS = ("duration_s", "gyro_bias_x_rps", "gyro_bias_y_rps", "gyro_bias_z_rps")

PathLike = Union[str, "os.PathLike[str]"]


def _output_path(log: PathLike, out_dir: Optional[PathLike]) -> Optional[str]:
    if out_dir is None:
        return None
    name = _liefuse.output_name(posixpath.basename(os.fspath(log)) if is_url(log) else os.fspath(log))
    if is_url(out_dir):
        return str(out_dir).rstrip("/") + "/" + name
    return os.path.join(os.fspath(out_dir), name)


def process_one(log: PathLike, out_dir: Optional[PathLike] = None, **options: Any) -> Dict[str, Any]:
    """One row of the table: replays ``log`` (a path or an fsspec URL) and writes its output into ``out_dir``
    (a folder or an fsspec URL; None writes nothing) as ``STEM.liefuse.mcap``. Never raises for a bad log: its
    row says ``failed`` (could not start) or ``damaged`` (stopped early, estimates before the damage kept)."""
    output = _output_path(log, out_dir)
    if output is not None and not is_url(output):
        os.makedirs(os.path.dirname(output) or ".", exist_ok=True)
    row: Dict[str, Any] = {c: None for c in COLUMNS}
    row.update(log=os.fspath(log), output=output or "", error="")
    try:
        result = replay(log, output, on_damage="return", **options)
    except (OSError, ValueError) as e:  # ReplayError does not reach here with on_damage="return"
        row.update(status="failed", error=str(e))
        return row
    s = result["summary"]
    bias = s["final_gyro_bias"] or [float("nan")] * 3
    row.update(
        status="ok" if s["failure"] is None else "damaged",
        duration_s=s["duration_s"],
        imu_messages=s["imu_messages"],
        mag_messages=s["mag_messages"],
        mag_paired=s["mag_paired"],
        acc_used=s["acc_use"].get("used", 0),
        mag_used=s["mag_use"].get("used", 0),
        estimates=s["estimates"],
        skipped=s["skipped_total"],
        reinitialised=s["reinitialised"],
        gyro_bias_x_rps=bias[0],
        gyro_bias_y_rps=bias[1],
        gyro_bias_z_rps=bias[2],
        error=s["failure"] or "",
    )
    return row


def _table(rows: List[Dict[str, Any]]) -> Dict[str, np.ndarray]:
    table: Dict[str, np.ndarray] = {}
    for c in COLUMNS:
        values = [r[c] for r in rows]
        if c in _INTEGERS:
            table[c] = np.array([-1 if v is None else v for v in values], dtype=np.int64)
        elif c in _FLOATS:
            table[c] = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
        else:
            table[c] = np.array(values, dtype=object)
    return table


def process(
    paths: Sequence[PathLike],
    client: Any = None,
    *,
    out_dir: Optional[PathLike] = None,
    n_workers: Optional[int] = None,
    **options: Any,
) -> Dict[str, np.ndarray]:
    """Replay every log of ``paths`` (local paths or fsspec URLs) and return one table.

    Args:
        paths: the logs.
        client: a ``dask.distributed.Client`` to run on; None starts a ``LocalCluster`` of ``n_workers``
            processes (default: the machine's cores), one thread each, and closes it at the end; ``"serial"`` runs
            in this process without Dask.
        out_dir: a folder or an fsspec URL that receives each log's estimates as ``STEM.liefuse.mcap`` (two logs
            with the same name are refused); None writes nothing.
        **options: the options of :func:`liefuse.replay` (and of :class:`liefuse.AttitudeFilter`), the same for
            every log.

    Returns:
        The table as a dict of columns (:data:`COLUMNS`, numpy arrays, one entry per log in the order of
        ``paths``): ``pandas.DataFrame(table)`` makes a data frame of it. Counts are -1 and figures NaN for a log
        that could not start; ``status`` is ``ok``, ``damaged`` or ``failed`` and ``error`` says why.
    """
    paths = list(paths)
    outputs = [_output_path(p, out_dir) for p in paths]
    if out_dir is not None:
        seen: Dict[str, PathLike] = {}
        for p, o in zip(paths, outputs):
            if o in seen:
                raise ValueError(f"{seen[o]} and {p} would both be written to {o}; rename one")
            seen[str(o)] = p
    if isinstance(client, str) and client == "serial":
        return _table([process_one(p, out_dir, **options) for p in paths])
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("fleet processing needs Dask: pip install 'liefuse[fleet]' (or client='serial')") from e
    own = client is None
    cluster = None
    if own:
        cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        futures = client.map(process_one, paths, out_dir=out_dir, pure=False, **options)
        rows = client.gather(futures)
    finally:
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return _table(rows)


def write_csv(table: Dict[str, np.ndarray], path: PathLike) -> None:
    """Write a table of :func:`process` as CSV, with the columns of ``liefuse replay ... --table`` (the same
    values; floats in Python's shortest form)."""
    import csv

    n = len(table["log"])
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(COLUMNS)
        for k in range(n):
            failed = table["status"][k] == "failed"
            cells = []
            for c in COLUMNS:
                v = table[c][k]
                if failed and c in _INTEGERS + _FLOATS:
                    cells.append("")
                elif c == "duration_s":
                    cells.append(f"{v:.3f}")
                elif c in _FLOATS:
                    cells.append("" if np.isnan(v) else repr(float(v)))
                else:
                    cells.append(str(v))
            w.writerow(cells)
