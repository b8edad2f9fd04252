"""The run report: what happened to each block, the pick order, the final state."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

#: A block's outcome. ``not_requested``: seen, but outside the request (another class than
#: ``--only``, or beyond ``--count``); not a failure, and not counted in the rate.
OUTCOMES = ("placed", "infeasible", "failed", "not_requested")


@dataclass
class BlockReport:
    """One block's story.

    Attributes:
        outcome: one of :data:`OUTCOMES` (None while in progress).
        reason: why it was skipped or failed (empty when placed).
        phase_s: time spent per state [s, on the rig's clock].
        xy: where it was seen, base frame [m].
    """

    name: str
    label: str
    bin: str
    xy: tuple[float, float]
    outcome: str | None = None
    reason: str = ""
    final_rms_px: float | None = None
    phase_s: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    attempts: int = 0
    failed_in: str = ""  # the state in which it failed

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "class": self.label,
            "bin": self.bin,
            "outcome": self.outcome or "failed",
            "reason": self.reason,
            "failed_in": self.failed_in,
            "final_rms_px": None if self.final_rms_px is None else round(self.final_rms_px, 4),
            "xy_m": [round(v, 4) for v in self.xy],
            "phase_s": {k: round(v, 3) for k, v in self.phase_s.items()},
        }


@dataclass
class RunReport:
    """The whole run (``picker run --json`` prints :meth:`to_json`)."""

    blocks: list[BlockReport] = field(default_factory=list)
    order: list[str] = field(default_factory=list)
    travel_m: float = 0.0
    state: str = "INIT"
    reason: str = ""
    transitions: int = 0
    sim_s: float = 0.0
    figures: list[str] = field(default_factory=list)
    events: list[str] = field(default_factory=list)  # dropped blocks, re-surveys, ...
    time_base: str = "simulated"  # the rig's clock: "simulated" (sim) or "wall" seconds

    @property
    def unit(self) -> str:
        """How the report's times read: ``"simulated s"`` or ``"s"``."""
        return "simulated s" if self.time_base == "simulated" else "s"

    @property
    def placed(self) -> int:
        return sum(b.outcome == "placed" for b in self.blocks)

    @property
    def requested(self) -> list[BlockReport]:
        """The blocks the request covers (every block but the ``not_requested`` ones)."""
        return [b for b in self.blocks if b.outcome != "not_requested"]

    def to_json(self) -> dict:
        return {
            "state": self.state,
            "reason": self.reason,
            "blocks": [b.to_json() for b in self.blocks],
            "order": self.order,
            "travel_m": round(self.travel_m, 4),
            "placed": self.placed,
            "requested": len(self.requested),
            "duration_s": round(self.sim_s, 3),
            "time_base": self.time_base,
            "events": self.events,
            "figures": self.figures,
        }

    def table(self) -> str:
        """The report as people read it: blocks in the order they were picked, times in
        simulated seconds on the simulator (its clock runs faster than the wall's)."""
        lines = [f"final state {self.state}" + (f": {self.reason}" if self.reason else "")]
        if self.order:
            lines.append(f"pick order {' -> '.join(self.order)} (travel {self.travel_m:.3f} m)")
        time_head = "sim s" if self.time_base == "simulated" else "time s"
        head = (
            f"{'block':<10} {'class':<8} {'bin':<12} {'outcome':<13} {'rms px':>7} "
            f"{time_head:>7}  reason"
        )
        lines += [head, "-" * len(head)]
        for b in self.blocks:
            rms = "" if b.final_rms_px is None else f"{b.final_rms_px:.3f}"
            t = sum(b.phase_s.values())
            lines.append(
                f"{b.name:<10} {b.label:<8} {b.bin:<12} {b.outcome or 'failed':<13} {rms:>7} "
                f"{t:>7.2f}  {b.reason}"
            )
        skipped = len(self.blocks) - len(self.requested)
        lines.append(
            f"{self.placed} of {len(self.requested)} requested blocks placed"
            + (f" ({skipped} not requested)" if skipped else "")
            + f" in {self.sim_s:.1f} {self.unit}"
        )
        lines += [f"note: {e}" for e in self.events]
        return "\n".join(lines)
