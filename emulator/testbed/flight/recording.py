"""What a flight writes: trajectory, per-frame law trace, raw serial capture.

Information: three files per run, all written at the end of the run from
memory (a flight of a few minutes is a few megabytes):

* ``trajectory.npz``: one array per column, one row per sample (the plant's
  truth and the firmware's estimates, see :data:`TRAJECTORY_COLUMNS`);
* ``law_trace.npz``: one row per 128 Hz law step; one array per field of
  ``LawInputs``, ``LawState`` (the state the step started from) and
  ``LawOutputs``, named ``"<struct>.<field>"`` with the field's C type as
  dtype, plus ``LawStateNext.<field>`` (the state it returned) and ``cycle``
  (the CPU cycle at which the step completed). Replaying row k through
  ``law_step(inputs_k, state_k)`` must give ``outputs_k`` and
  ``state_next_k`` bit for bit (``docs/flight.md``);
* ``serial_tx.hxraw``: every byte the emulated FlightCtrl put on USART0's TX
  line, with the CPU cycle at which it started to leave the shift register,
  in the simple format of :func:`write_raw_capture` (the emulator must not
  import the ground station, whose capture format is wall-clock based).

This module imports neither ``firmware`` nor ``plant``: the law records are
read through their ``FIELDS`` and ``values()`` (``firmware/law/structs.py``).
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

RAW_MAGIC = b"HXRAWTX1"
"""First 8 bytes of a raw serial capture."""
_RAW_HEAD = struct.Struct("<8sII")  # magic, F_CPU (Hz), byte count

C_DTYPES: dict[str, Any] = {
    "int8_t": np.int8,
    "uint8_t": np.uint8,
    "int16_t": np.int16,
    "uint16_t": np.uint16,
    "int32_t": np.int32,
    "uint32_t": np.uint32,
}
"""C type of a law field -> numpy dtype of its trace array."""

TRAJECTORY_COLUMNS: dict[str, int] = {
    "t_s": 1,
    "pos_ned_m": 3,
    "vel_ned_m_s": 3,
    "euler_rad": 3,
    "rates_rad_s": 3,
    "motor_setpoint": 6,
    "rotor_rad_s": 6,
    "target_ned_m": 3,
    "est_euler_rad": 3,
    "est_rates_rad_s": 3,
    "est_alt_m": 1,
    "est_climb_m_s": 1,
    "law_mode": 1,
    "fc_mode": 1,
    "rotor_effectiveness_true": 6,
}
"""Trajectory columns and their widths. Truth: ``pos_ned_m`` (NED, m), ``vel_ned_m_s``,
``euler_rad`` (roll, pitch, yaw), ``rates_rad_s`` (body p, q, r), ``rotor_rad_s``;
commands: ``motor_setpoint`` (BL-Ctrl 0..255); ``target_ned_m`` (the vision target, NaN
when none); estimates from the law's outputs: ``est_euler_rad``, ``est_rates_rad_s``,
``est_alt_m`` (up, above the ground reference), ``est_climb_m_s`` (up); ``law_mode`` (the
law's mode output), ``fc_mode`` (the firmware's motor mode); ``rotor_effectiveness_true``
(the plant's true effectiveness factor of rotors 1..6: 1 nominal, 0 lost or dropped)."""


class LawRecord(Protocol):
    """What the recorder needs of a law record (``firmware.law.structs`` records)."""

    FIELDS: tuple[tuple[str, str], ...]

    def values(self) -> tuple[int, ...]: ...


class TrajectoryRecorder:
    """Collects trajectory rows; :meth:`arrays` / :meth:`save` give one array per column."""

    def __init__(self, columns: dict[str, int] | None = None) -> None:
        self.columns = dict(columns or TRAJECTORY_COLUMNS)
        self._rows: dict[str, list[Any]] = {k: [] for k in self.columns}

    def append(self, **values: Any) -> None:
        """One row; columns not given (or None) are NaN. Unknown columns are an error.

        Values are numbers (width-1 columns) or sequences of numbers; they are
        typed ``Any`` so that compiled code accepts any numeric type (numpy scalars, tuples, lists).
        """
        for key in values:
            if key not in self.columns:
                raise KeyError(f"unknown trajectory column {key!r}")
        for key, width in self.columns.items():
            v = values.get(key)
            if v is None:
                self._rows[key].append(np.nan if width == 1 else (np.nan,) * width)
            else:
                self._rows[key].append(v)

    def __len__(self) -> int:
        return len(self._rows["t_s"]) if "t_s" in self._rows else 0

    def arrays(self) -> dict[str, np.ndarray]:
        """Column name -> float64 array of shape (n,) or (n, width)."""
        out = {}
        for key, width in self.columns.items():
            a = np.asarray(self._rows[key], dtype=np.float64)
            out[key] = a.reshape(len(a), width) if width > 1 else a.reshape(len(a))
        return out

    def save(self, path: Path) -> None:
        """Write ``trajectory.npz`` (uncompressed, deterministic)."""
        save_npz(path, self.arrays())


def _values_getter(fields: tuple[tuple[str, str], ...]) -> Callable[[Any], tuple[int, ...]]:
    """A C-level ``rec.values()``: the field values in ``fields`` order, as a tuple."""
    names = [n for n, _ in fields]
    if len(names) == 1:
        one = attrgetter(names[0])
        return lambda rec: (one(rec),)
    return attrgetter(*names)


class LawTraceRecorder:
    """Collects one row per law step (see the module docstring for the file's layout)."""

    STRUCTS: ClassVar[tuple[str, ...]] = ("LawInputs", "LawState", "LawOutputs", "LawStateNext")

    def __init__(self) -> None:
        self._fields: dict[str, tuple[tuple[str, str], ...]] = {}
        self._rows: dict[str, list[tuple[int, ...]]] = {s: [] for s in self.STRUCTS}
        self._getters: dict[str, Callable[[LawRecord], tuple[int, ...]]] = {}
        """Per struct, ``attrgetter`` of its fields: the same tuple as ``rec.values()``."""
        self.cycles: list[int] = []

    def append(
        self,
        cycle: int,
        inputs: LawRecord,
        state: LawRecord,
        outputs: LawRecord,
        state_next: LawRecord,
    ) -> None:
        """One law step: its inputs, the state it started from, its outputs and new state."""
        getters = self._getters
        for name, rec in zip(self.STRUCTS, (inputs, state, outputs, state_next), strict=True):
            get = getters.get(name)
            if get is None:
                self._fields[name] = tuple(rec.FIELDS)
                get = _values_getter(self._fields[name])
                getters[name] = get
            self._rows[name].append(get(rec))
        self.cycles.append(cycle)

    def __len__(self) -> int:
        return len(self.cycles)

    def arrays(self) -> dict[str, np.ndarray]:
        """``"<struct>.<field>"`` -> array with the field's C type; plus ``cycle`` (int64)."""
        out: dict[str, np.ndarray] = {"cycle": np.asarray(self.cycles, dtype=np.int64)}
        for name in self.STRUCTS:
            fields = self._fields.get(name, ())
            rows = self._rows[name]
            table = np.asarray(rows, dtype=np.int64).reshape(len(rows), len(fields))
            for j, (fname, ctype) in enumerate(fields):
                if ctype not in C_DTYPES:
                    raise ValueError(f"{name}.{fname}: C type {ctype!r} has no trace dtype")
                col = table[:, j]
                info = np.iinfo(C_DTYPES[ctype])
                if len(col) and (col.min() < info.min or col.max() > info.max):
                    raise ValueError(f"{name}.{fname} holds a value outside {ctype}")
                out[f"{name}.{fname}"] = col.astype(C_DTYPES[ctype])
        return out

    def save(self, path: Path) -> None:
        """Write ``law_trace.npz``."""
        save_npz(path, self.arrays())


LAMBDA_ONE_Q14 = 16384
"""lambda_hat = 1 in the firmware's Q14 (``AdaptiveOutputs.lam_q14_*``)."""


class AdaptiveTraceRecorder:
    """One row per law step while the firmware has adaptive outputs (``adaptive_trace.npz``).

    Arrays: ``cycle`` (int64, CPU cycle of the law step), ``t_s`` (cycle / F_CPU, s),
    ``lambda_q14`` (int32, n x 6: ``lam_q14_1..6``, Q14, 16384 = 1) and ``rotor``
    (int8: the rotor 1..6 h(e) chose, 0 when not armed). The firmware's
    ``fw.adaptive_out`` (``firmware/law/adaptive_structs.py``) is read at the law hook.
    """

    def __init__(self, f_cpu: int) -> None:
        self.f_cpu = f_cpu
        self.cycles: list[int] = []
        self.lam: list[tuple[int, ...]] = []
        self.rotor: list[int] = []

    def append(self, cycle: int, out: Any) -> None:
        """One frame's ``AdaptiveOutputs`` (attributes ``lam_q14_1..6`` and ``rotor``)."""
        self.cycles.append(cycle)
        self.lam.append(
            (
                int(out.lam_q14_1), int(out.lam_q14_2), int(out.lam_q14_3),
                int(out.lam_q14_4), int(out.lam_q14_5), int(out.lam_q14_6),
            )
        )  # fmt: skip
        self.rotor.append(int(out.rotor))

    def __len__(self) -> int:
        return len(self.cycles)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``adaptive_trace.npz`` (see the class docstring)."""
        cyc = np.asarray(self.cycles, dtype=np.int64)
        return {
            "cycle": cyc,
            "t_s": cyc / float(self.f_cpu),
            "lambda_q14": np.asarray(self.lam, dtype=np.int32).reshape(len(cyc), 6),
            "rotor": np.asarray(self.rotor, dtype=np.int8),
        }


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` to ``path`` exactly (no ``.npz`` appended)."""
    named: Any = arrays  # np.savez's stubs type **kwds like its keyword arguments (allow_pickle)
    with open(path, "wb") as fh:
        np.savez(fh, **named)


@dataclass
class RawCapture:
    """Bytes sent on a serial line and the CPU cycle of each (see :func:`write_raw_capture`)."""

    f_cpu_hz: int
    data: bytes
    cycles: np.ndarray


def write_raw_capture(
    path: Path, data: bytes | bytearray, cycles: Iterable[int], f_cpu_hz: int
) -> str:
    """Write a raw capture and return its SHA-256 hex digest.

    Layout (little endian)::

        magic "HXRAWTX1" (8) | f_cpu_hz u32 | n u32 | data[n] | cycle u64[n]

    ``cycle[i]``: CPU cycle at which byte ``i`` started to leave USART0 (the
    time base of the emulator; seconds = cycle / f_cpu_hz).
    """
    cyc = np.asarray(list(cycles), dtype="<u8")
    if len(cyc) != len(data):
        raise ValueError(f"{len(data)} bytes but {len(cyc)} timestamps")
    if len(cyc) > 1 and np.any(np.diff(cyc.astype(np.int64)) < 0):
        raise ValueError("capture timestamps must not decrease")
    blob = _RAW_HEAD.pack(RAW_MAGIC, f_cpu_hz, len(data)) + bytes(data) + cyc.tobytes()
    Path(path).write_bytes(blob)
    return hashlib.sha256(blob).hexdigest()


class RawCaptureError(ValueError):
    """A file that is not a well-formed raw capture (the message says why)."""


def read_raw_capture(path: Path) -> RawCapture:
    """Read a raw capture; :class:`RawCaptureError` if it is not one or is truncated."""
    blob = Path(path).read_bytes()
    if len(blob) < _RAW_HEAD.size:
        raise RawCaptureError(f"{path}: {len(blob)} bytes, shorter than the header")
    magic, f_cpu, n = _RAW_HEAD.unpack_from(blob)
    if magic != RAW_MAGIC:
        raise RawCaptureError(f"{path}: not a raw serial capture (magic {magic!r})")
    want = _RAW_HEAD.size + 9 * n
    if len(blob) != want:
        raise RawCaptureError(f"{path}: {len(blob)} bytes, a capture of {n} bytes has {want}")
    start = _RAW_HEAD.size
    data = blob[start : start + n]
    cycles = np.frombuffer(blob, dtype="<u8", count=n, offset=start + n).astype(np.int64)
    return RawCapture(f_cpu, data, cycles)


def file_digest(path: Path) -> str:
    """SHA-256 hex digest of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
