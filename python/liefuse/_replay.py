"""``liefuse.replay``: an MCAP log through the attitude filter, the estimates as numpy arrays."""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Union

import numpy as np

from . import _liefuse

__all__ = ["ReplayError", "replay", "is_url"]

_USE_NAMES = np.asarray(_liefuse.vector_use_names())

Source = Union[str, "os.PathLike[str]", bytes]


class ReplayError(ValueError):
    """The replay stopped early: a truncated or corrupt file, a log without an IMU channel, or (``strict=True``)
    the first message it could not use. The message is the one ``liefuse replay`` prints after ``error:``;
    ``result`` holds every estimate made before the damage, as :func:`replay` returns them."""

    def __init__(self, message: str, result: Dict[str, Any]) -> None:
        super().__init__(message)
        self.result = result


def is_url(path: Any) -> bool:
    """Whether ``path`` names a file through fsspec (``s3://``, ``gs://``, ``memory://``, ...) rather than a local
    path (``file://`` URLs are local)."""
    return isinstance(path, str) and "://" in path and not path.startswith("file://")


def _local(path: Any) -> Any:
    return path[len("file://") :] if isinstance(path, str) and path.startswith("file://") else path


def _fsspec() -> Any:
    try:
        import fsspec
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("URLs need fsspec: pip install 'liefuse[fleet]'") from e
    return fsspec


def replay(
    source: Source,
    output: Optional[Union[str, "os.PathLike[str]"]] = None,
    *,
    on_damage: str = "raise",
    **options: Any,
) -> Dict[str, Any]:
    """Replay an MCAP log (ROS 2 ``sensor_msgs/msg/Imu`` and ``MagneticField``, CDR or JSON) through the attitude
    filter, with the reader of ``liefuse replay``; the estimates are those the CLI writes, exactly.

    Args:
        source: a path, an fsspec URL (``s3://...``; needs fsspec), or the file's bytes.
        output: also write the estimates as MCAP here (``/liefuse/pose``, ``/liefuse/gyro_bias``), a path or an
            fsspec URL; None writes nothing.
        on_damage: ``"raise"`` (default) raises :class:`ReplayError` when the replay stops early, with the
            estimates made before the damage in its ``result``; ``"return"`` returns them, with
            ``result["summary"]["failure"]`` saying why.
        **options: the replay's ``use_mag`` (True), ``imu_topic``, ``mag_topic`` (None: found by schema),
            ``strict`` (False: skip and count what cannot be used), ``max_record_mib`` (64: the bound on memory),
            ``reorder_window_s`` (0.05), ``plot`` (a PNG path), and any option of :class:`AttitudeFilter`.

    Returns:
        A dict: ``t_ns`` (N,) int64 stamps, ``log_time_ns`` (N,), ``quaternions`` (N, 4) body-to-ENU w x y z,
        ``gyro_bias`` (N, 3) rad/s, ``acc_use`` and ``mag_use`` (N,) str (how each update used the sensor, the
        names of ``AttitudeFilter.last_report``), ``epoch`` (N,) int64 (times the filter was initialised again
        before the estimate, after a gap or a clock jump), and ``summary`` (a dict of the CLI's figures).

    Raises:
        OSError: the input or output cannot be opened (``FileNotFoundError`` for a missing file).
        TypeError: an unknown option.
        ValueError: an invalid option value; :class:`ReplayError` (a ``ValueError``) when the replay stopped early.
    """
    if on_damage not in ("raise", "return"):
        raise ValueError(f"on_damage must be 'raise' or 'return', got {on_damage!r}")
    if is_url(source):
        with _fsspec().open(source, "rb") as f:
            source = f.read()
    source = _local(source)
    if isinstance(source, (bytearray, memoryview)):
        source = bytes(source)
    remote_output = is_url(output)
    result, data = _liefuse.replay_log(
        source,
        None if remote_output else _local(output),
        return_output=remote_output,
        **options,
    )
    if remote_output and data is not None:
        with _fsspec().open(output, "wb") as f:
            f.write(data)
    result["acc_use"] = _USE_NAMES[result.pop("acc_use_code")]
    result["mag_use"] = _USE_NAMES[result.pop("mag_use_code")]
    failure = result["summary"]["failure"]
    if failure is not None and on_damage == "raise":
        raise ReplayError(failure, result)
    return result
