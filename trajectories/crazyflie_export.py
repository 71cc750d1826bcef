"""Crazyflie export of any generator's trajectory (item 9 of issue 4).

The implementation is :mod:`quadopt.crazyflie` (it only needs the core Trajectory type, and
the core CLI uses it, which may not import this package); this module re-exports it under
short names: :func:`write_csv`, :func:`read_csv`, :func:`to_rows` and the format constants.
"""

from __future__ import annotations

from quadopt.crazyflie import (BYTES_PER_PIECE, FIRMWARE_MEMORY_BYTES, HEADER, MAX_PIECES, crazyflie_rows,
                               read_crazyflie_csv, write_crazyflie_csv)

__all__ = ["HEADER", "FIRMWARE_MEMORY_BYTES", "BYTES_PER_PIECE", "MAX_PIECES", "write_csv", "read_csv", "to_rows"]

write_csv = write_crazyflie_csv
read_csv = read_crazyflie_csv
to_rows = crazyflie_rows
