"""Time columns of the ArmPi recordings in every form the robot's public data use, to seconds.

The 2024 condition-monitoring files stamp rows with ROS seconds (``79234.0152``); the 2023 course recordings and
spreadsheet exports of the same logger use date-time text: ``2023-12-15 14:29:29``, ``20-Nov-2023 10:41:19``,
``11/20/2023 15:22`` (minutes only) or a time of day ``16:03:03.178``. :func:`parse_times` turns one column into
seconds and reports its resolution; :func:`spread_within_stamps` places rows that share a coarse stamp evenly
inside it (the bus was read at 5-10 Hz, so a 1 s stamp covers several rows).
"""

from __future__ import annotations

import datetime as dt
import re

import numpy as np

#: Date-time layouts (``strptime``), tried in order; the first that reads the first stamp is kept for the column.
_LAYOUTS = (
    ("%Y-%m-%d %H:%M:%S.%f", None), ("%Y-%m-%d %H:%M:%S", 1.0), ("%Y-%m-%d %H:%M", 60.0),
    ("%d-%b-%Y %H:%M:%S.%f", None), ("%d-%b-%Y %H:%M:%S", 1.0), ("%d-%b-%Y %H:%M", 60.0),
    ("%m/%d/%Y %H:%M:%S.%f", None), ("%m/%d/%Y %H:%M:%S", 1.0), ("%m/%d/%Y %H:%M", 60.0),
    ("%H:%M:%S.%f", None), ("%H:%M:%S", 1.0), ("%H:%M", 60.0),
)
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
_EPOCH = dt.datetime(1970, 1, 1)


class TimeError(ValueError):
    """A stamp that cannot be read; ``row`` is its 0-based index in the column."""

    def __init__(self, row: int, message: str):
        """Keep the row for the caller's one-line message."""
        super().__init__(message)
        self.row = row


def parse_times(cells: list[str]) -> tuple[np.ndarray, float]:
    """One time column as seconds.

    Args:
        cells: the column's text, one cell per row.

    Returns:
        (n,) float64 s and the stamp resolution in s: 60 or 1 for text stamps without fractions, 0 for numbers and
        fractional text (no rounding to undo). Numbers are taken as seconds; date-time text as seconds from
        1970-01-01; a time of day as seconds from midnight, plus a day wherever the clock wraps past midnight.

    Raises:
        TimeError: an empty or unreadable stamp (in the column's layout, fixed by its first stamp).
    """
    if not cells:
        return np.zeros(0), 0.0
    first = cells[0].strip()
    if _NUMBER.match(first):
        out = np.empty(len(cells))
        for i, cell in enumerate(cells):
            try:
                out[i] = float(cell)
            except ValueError:
                raise TimeError(i, f"time {cell!r} is not a number like the column's first stamp") from None
        return out, 0.0
    for layout, resolution in _LAYOUTS:
        try:
            dt.datetime.strptime(first, layout)
        except ValueError:
            continue
        return _parse_text(cells, layout), (resolution or 0.0)
    raise TimeError(0, f"time {first!r} is neither seconds nor a date-time such as 2023-12-15 14:29:29, "
                       "20-Nov-2023 10:41:19, 11/20/2023 15:22 or 16:03:03.178")


def _parse_text(cells: list[str], layout: str) -> np.ndarray:
    """Every cell in ``layout`` -> seconds (see :func:`parse_times`)."""
    out = np.empty(len(cells))
    for i, cell in enumerate(cells):
        try:
            stamp = dt.datetime.strptime(cell.strip(), layout)
        except ValueError:
            raise TimeError(i, f"time {cell!r} does not match the column's layout {layout}") from None
        out[i] = (stamp - _EPOCH).total_seconds()
    if "%Y" not in layout:  # a time of day: a day later wherever the clock goes back by more than half a day
        out += 86400.0 * np.concatenate([[0], np.cumsum(np.diff(out) < -43200.0)])
    return out


def spread_within_stamps(times: np.ndarray, resolution: float) -> tuple[np.ndarray, bool]:
    """Place rows that share a stamp of ``resolution`` s evenly inside it.

    A group of m rows stamped s becomes s, s + r/m, ..., s + (m - 1) r/m. Nothing changes when every stamp is
    distinct or ``resolution`` is 0.

    Args:
        times: (n,) s, non-decreasing.
        resolution: s, the stamps' resolution (:func:`parse_times`).

    Returns:
        (n,) s and whether any rows were spread.
    """
    if resolution <= 0.0 or times.size < 2 or np.all(np.diff(times) > 0):
        return times, False
    out = times.astype(float).copy()
    starts = np.flatnonzero(np.concatenate([[True], np.diff(times) != 0]))
    ends = np.append(starts[1:], times.size)
    for a, b in zip(starts, ends, strict=True):
        out[a:b] = times[a] + resolution * np.arange(b - a) / (b - a)
    return out, True
