"""What a bus counts (:class:`BusStats`) and what a group read returns (:class:`Reply`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BusStats", "Reply"]


@dataclass
class BusStats:
    """Counts of what happened on the bus since it was opened.

    ``retries`` counts instructions sent again; the fault counters count each failed
    attempt by its cause; ``failures`` counts operations that ran out of retries.
    """

    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    corrupt: int = 0
    tx_failures: int = 0
    lost_writes: int = 0
    rejected: int = 0
    failures: int = 0

    @property
    def faults(self) -> int:
        """Every detected fault: timeouts, corrupt packets, failed sends and lost writes."""
        return self.timeouts + self.corrupt + self.tx_failures + self.lost_writes

    def as_dict(self) -> dict[str, int]:
        return {
            "transactions": self.transactions,
            "retries": self.retries,
            "timeouts": self.timeouts,
            "corrupt": self.corrupt,
            "tx_failures": self.tx_failures,
            "lost_writes": self.lost_writes,
            "rejected": self.rejected,
            "failures": self.failures,
        }


@dataclass(frozen=True)
class Reply:
    """One servo's status packet from a group read: its data bytes and its error byte."""

    data: bytes
    error: int
