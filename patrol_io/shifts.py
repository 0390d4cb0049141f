"""The patrol shifts (the MPD tours): DAY 07-15, EVENING 15-23, MIDNIGHT 23-07, local time.

Episodes are shifts (the environment), forecasts are scored per shift (the
evaluation), and DC's SHIFT column names the tour a report was taken in (the
ingest checks which reading of the times agrees with it).
"""

from __future__ import annotations

import numpy as np

# name -> (first hour, end hour) of the local day; an end past 24 runs into the next day
SHIFTS = {"DAY": (7, 15), "EVENING": (15, 23), "MIDNIGHT": (23, 31)}


def shift_codes(hours: np.ndarray) -> np.ndarray:
    """Index into SHIFTS (0 DAY, 1 EVENING, 2 MIDNIGHT) of each local hour of the day (0-23)."""
    hours = np.asarray(hours)
    codes = np.full(hours.shape, -1, dtype=np.int64)
    for i, (a, b) in enumerate(SHIFTS.values()):
        inside = ((hours >= a) & (hours < b)) | ((hours + 24 >= a) & (hours + 24 < b))
        codes[inside & (codes < 0)] = i
    return codes
