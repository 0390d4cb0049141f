"""The patrol shifts (the MPD tours): DAY 07-15, EVENING 15-23, MIDNIGHT 23-07, local time.

Episodes are shifts (the environment), forecasts are scored per shift (the
evaluation), and DC's SHIFT column names the tour a report was taken in (the
ingest checks which reading of the times agrees with it).
"""

from __future__ import annotations

import numpy as np

# name -> (first hour, end hour) of the local day; an end past 24 runs into the next day
SHIFTS = {"DAY": (7, 15), "EVENING": (15, 23), "MIDNIGHT": (23, 31)}


def check_shift(shift: str) -> None:
    """Refuse a name that is not one of SHIFTS."""
    if shift not in SHIFTS:
        msg = f"shift must be one of {list(SHIFTS)}, not {shift!r}"
        raise ValueError(msg)


def shift_window_s(shift: str) -> tuple[int, int]:
    """(start, end) of ``shift`` in nominal seconds since local midnight (end past 86 400:
    the next day). A DST day moves SUMO's clock by an hour; the env localises the hours."""
    check_shift(shift)
    first, end = SHIFTS[shift]
    return first * 3600, end * 3600


def shift_codes(hours: np.ndarray) -> np.ndarray:
    """Index into SHIFTS (0 DAY, 1 EVENING, 2 MIDNIGHT) of each local hour of the day (0-23)."""
    hours = np.asarray(hours)
    codes = np.full(hours.shape, -1, dtype=np.int64)
    for i, (a, b) in enumerate(SHIFTS.values()):
        inside = ((hours >= a) & (hours < b)) | ((hours + 24 >= a) & (hours + 24 < b))
        codes[inside & (codes < 0)] = i
    return codes
