"""Law replay: a recorded flight's per-frame law inputs through the current or a changed law.

Information: ``law_trace.npz`` (``emulator.testbed.flight.recording``) holds, for
every 128 Hz frame k, the law's inputs, the state the frame started from, its
outputs and the state it returned. :func:`replay` feeds the recorded inputs
through ``law_step`` *open loop*: the plant does not react, the law carries its
own state from the recorded state of frame 0, and each frame's outputs (and new
state) are compared with the recorded ones. Where the firmware itself
discontinued the state (a reset: recorded state k+1 is not recorded state-next
k), the replay takes the recorded state again and counts a resync.

With the unchanged law the replay must reproduce every output bit for bit
(``tests/test_replay_law.py``); with a changed law it says at which frame the
outputs first differ, by how much, and how many frames differ per output.

A ground-station capture (``serial_tx.hxraw`` or ``fcgs log --capture``) holds
the 50 Hz debug stream, not the law's per-frame inputs, so it cannot be
replayed; :func:`load_trace` says so.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware.law.structs import LawInputs, LawState

F_CPU = 20_000_000
"""CPU clock of the trace's cycle column, Hz."""


class ReplayError(ValueError):
    """A run directory or file that holds no replayable law trace."""


def load_trace(path: Path) -> dict[str, np.ndarray]:
    """The arrays of ``law_trace.npz`` in ``path`` (a run directory or the file itself)."""
    path = Path(path)
    f = path / "law_trace.npz" if path.is_dir() else path
    if not f.exists():
        raise ReplayError(f"{path}: no law_trace.npz (fly with fcemu fly or fcemu sweep --only)")
    if f.suffix != ".npz":
        raise ReplayError(
            f"{f}: a capture holds the 50 Hz debug stream, not the law's per-frame inputs; "
            "replay needs the run's law_trace.npz"
        )
    try:
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{f}: not a law trace ({exc})") from None
    if "LawInputs.motors_running" not in arrays:
        raise ReplayError(f"{f}: not a law trace (no LawInputs columns)")
    return arrays


@dataclass
class FieldDiff:
    """How one output differs over the replay."""

    frames: int = 0
    first_frame: int | None = None
    max_abs: int = 0


@dataclass
class ReplayResult:
    """The comparison of a replay with the recording."""

    frames: int
    resyncs: int
    outputs: dict[str, np.ndarray]
    """Replayed outputs, one int64 array per ``LawOutputs`` field."""
    recorded: dict[str, np.ndarray]
    out_diffs: dict[str, FieldDiff] = field(default_factory=dict)
    state_diffs: dict[str, FieldDiff] = field(default_factory=dict)
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def identical(self) -> bool:
        return not self.out_diffs and not self.state_diffs

    @property
    def first_frame(self) -> int | None:
        firsts = [d.first_frame for d in self.out_diffs.values() if d.first_frame is not None]
        return min(firsts) if firsts else None

    def differing_frames(self) -> int:
        if not self.out_diffs:
            return 0
        mask = np.zeros(self.frames, dtype=bool)
        for name in self.out_diffs:
            mask |= self.outputs[name] != self.recorded[name]
        return int(mask.sum())


def _records(arrays: dict[str, np.ndarray], struct: str, cls: Any) -> list[Any]:
    names = [n for n, _ in cls.FIELDS]
    cols = [arrays[f"{struct}.{n}"].astype(np.int64).tolist() for n in names]
    return [cls(**dict(zip(names, vals, strict=True))) for vals in zip(*cols, strict=True)]


def replay(
    arrays: dict[str, np.ndarray],
    law_step: Callable[[Any, Any], tuple[Any, Any]],
) -> ReplayResult:
    """Replay the trace through ``law_step`` (see the module docstring)."""
    inputs = _records(arrays, "LawInputs", LawInputs)
    states = _records(arrays, "LawState", LawState)
    n = len(inputs)
    out_names = [k.split(".", 1)[1] for k in arrays if k.startswith("LawOutputs.")]
    st_names = [k.split(".", 1)[1] for k in arrays if k.startswith("LawStateNext.")]
    rec_next = {k: arrays[f"LawStateNext.{k}"].astype(np.int64) for k in st_names}
    rec_state = {k: arrays[f"LawState.{k}"].astype(np.int64) for k in st_names}
    outs = {k: np.zeros(n, dtype=np.int64) for k in out_names}
    nexts = {k: np.zeros(n, dtype=np.int64) for k in st_names}
    resyncs = 0
    state = states[0] if n else None
    for k in range(n):
        out, nxt = law_step(inputs[k], state)
        for name in out_names:
            outs[name][k] = getattr(out, name)
        for name in st_names:
            nexts[name][k] = getattr(nxt, name)
        if k + 1 < n:
            continuous = all(rec_state[f][k + 1] == rec_next[f][k] for f in st_names)
            if continuous:
                state = nxt
            else:
                state = states[k + 1]
                resyncs += 1
    recorded = {k: arrays[f"LawOutputs.{k}"].astype(np.int64) for k in out_names}
    res = ReplayResult(n, resyncs, outs, recorded)
    res.t_s = (
        arrays["cycle"].astype(np.float64) / F_CPU if "cycle" in arrays else np.arange(n) / 128.0
    )
    for name in out_names:
        d = outs[name] - recorded[name]
        nz = np.nonzero(d)[0]
        if len(nz):
            res.out_diffs[name] = FieldDiff(len(nz), int(nz[0]), int(np.abs(d).max()))
    for name in st_names:
        d = nexts[name] - rec_next[name]
        nz = np.nonzero(d)[0]
        if len(nz):
            res.state_diffs[name] = FieldDiff(len(nz), int(nz[0]), int(np.abs(d).max()))
    return res


def format_result(res: ReplayResult, source: str, law: str) -> str:
    """The report ``fcemu replay-law`` prints."""
    lines = [f"replayed {res.frames} frames of {source} through {law} (open loop)"]
    if res.resyncs:
        lines.append(
            f"  the recorded state was discontinued {res.resyncs} times (resets): resynced"
        )
    if res.identical:
        lines.append(f"identical: {res.frames} frames")
        return "\n".join(lines)
    k = res.first_frame
    if k is not None:
        parts = [
            f"{name} {int(res.recorded[name][k])} -> {int(res.outputs[name][k])}"
            f" ({int(res.outputs[name][k] - res.recorded[name][k]):+d})"
            for name in res.out_diffs
            if res.outputs[name][k] != res.recorded[name][k]
        ]
        lines.append(f"first differing frame: {k} (t = {res.t_s[k]:.3f} s): " + ", ".join(parts))
        lines.append(f"differing frames: {res.differing_frames()} of {res.frames}")
        for name, d in sorted(res.out_diffs.items(), key=lambda kv: kv[1].first_frame or 0):
            lines.append(
                f"  {name:14s} {d.frames:6d} frames differ, first at {d.first_frame}, max |diff| {d.max_abs}"
            )
    else:
        lines.append("outputs identical; only the law's internal state differs")
    if res.state_diffs:
        first = min(res.state_diffs.items(), key=lambda kv: kv[1].first_frame or 0)
        lines.append(
            f"state: {len(res.state_diffs)} fields differ; first {first[0]} at frame {first[1].first_frame}"
        )
    return "\n".join(lines)


def plot_result(res: ReplayResult, path: Path, title: str) -> Path:
    """Recorded against replayed motor setpoints and attitude commands, and their difference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [
        n for n in ("motor1", "motor2", "motor3", "motor4", "motor5", "motor6") if n in res.outputs
    ]
    cmds = [
        n for n in ("cmd_az_q8", "cmd_pdot_q8", "cmd_qdot_q8", "cmd_rdot_q8") if n in res.outputs
    ]
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for n in names:
        (line,) = axs[0].plot(res.t_s, res.recorded[n], lw=0.8, label=f"{n} recorded")
        axs[0].plot(res.t_s, res.outputs[n], "--", lw=0.8, color=line.get_color())
    axs[0].set_ylabel("setpoint (solid: recorded, dashed: replayed)")
    for n in cmds:
        (line,) = axs[1].plot(res.t_s, res.recorded[n], lw=0.8, label=n)
        axs[1].plot(res.t_s, res.outputs[n], "--", lw=0.8, color=line.get_color())
    axs[1].set_ylabel("commands, Q8")
    axs[1].legend(fontsize=7, ncol=4)
    for n in names + cmds:
        axs[2].plot(res.t_s, res.outputs[n] - res.recorded[n], lw=0.8, label=n)
    axs[2].set_ylabel("replayed - recorded")
    axs[2].set_xlabel("t, s since power-on")
    axs[2].legend(fontsize=7, ncol=5)
    k = res.first_frame
    if k is not None:
        for ax in axs:
            ax.axvline(res.t_s[k], color="k", lw=0.6, ls=":")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
