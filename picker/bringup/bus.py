"""Bring-up step *port and bus*: who answers on the arm's serial port, and who is missing.

The servo map's IDs are pinged at its baud rate and protocol (and a few IDs beyond, to see
a servo that kept a factory ID). A missing ID is looked for at every other baud rate an
MX-28 supports; the likely cause is named: found at another baud (wrong baud), every servo
from one on along the daisy chain silent (the cable into it, or its power), a single
silent one (its ID changed, or two servos share it: their answers collide). Every answer's
model number is checked against the model the map names.
"""

from __future__ import annotations

from picker.bringup.state import StepResult
from picker.dynamixel.control_table import control_table
from picker.dynamixel.servo_map import ServoMap
from picker.hardware.ports import list_serial_ports
from picker.hardware.scan import FoundServo, scan_bus

__all__ = ["MX28_BAUDS", "check_bus", "serial_ports"]

#: The baud rates an MX-28 (protocol 1.0 firmware) can be set to that the SDK can open
#: (not 200k, 250k, 400k, 2.25M), most likely first.
MX28_BAUDS = (1_000_000, 57_600, 115_200, 9_600, 2_500_000, 3_000_000, 500_000, 19_200)

#: IDs beyond the map's highest that are pinged too (a new servo keeps factory ID 1; a
#: misnumbered one is usually near the others).
EXTRA_IDS = 3


def serial_ports() -> list[str]:
    """The serial ports this machine has now (for the real arm's ``--port``)."""
    return list_serial_ports()


def check_bus(port: str, servo_map: ServoMap, *, latency_ms: float = 16.0) -> StepResult:
    """Scan ``port`` for the servos of ``servo_map``; pass when every ID answers at the
    map's baud with the map's model.

    Figure: ``servos answering: 5/5``. Advice names the missing IDs and the likely cause.
    """
    baud, protocol = servo_map.joints[0].baud, servo_map.joints[0].protocol
    want = {s.id: s for s in servo_map.servos}
    ids = range(0, max(want) + 1 + EXTRA_IDS)
    found = scan_bus(port, bauds=(baud,), protocols=(protocol,), ids=ids, latency_ms=latency_ms)
    by_id = {f.servo_id: f for f in found}
    missing = [s for s in servo_map.servos if s.id not in by_id]
    strangers = sorted(set(by_id) - set(want))
    problems = [_model_problem(want[i].model, by_id[i], want[i].name) for i in want if i in by_id]
    problems = [p for p in problems if p]
    if missing:
        others = [b for b in MX28_BAUDS if b != baud]
        elsewhere = scan_bus(
            port, bauds=others, protocols=(protocol,), ids=[s.id for s in missing],
            latency_ms=latency_ms,
        )  # fmt: skip
        problems.insert(0, _missing_cause(servo_map, missing, elsewhere, strangers, baud))
    elif strangers:
        problems.append(f"ID {', '.join(map(str, strangers))} answers but is not in the map")
    figure = f"servos answering at {baud} baud: {len(want) - len(missing)}/{len(want)}"
    data = {
        "port": port, "baud": baud,
        "found": [{"id": f.servo_id, "model_number": f.model_number, "model": f.model}
                  for f in found],
        "missing": [s.id for s in missing], "strangers": strangers,
    }  # fmt: skip
    ok = not missing and not [p for p in problems if "model" in p]
    return StepResult("pass" if ok else "fail", figure, "; ".join(problems) if not ok else "", data)


def _model_problem(model: str, f: FoundServo, name: str) -> str:
    expected = control_table(model).model_number
    if f.model_number == expected:
        return ""
    return (
        f"servo {f.servo_id} ({name}) is model number {f.model_number} ({f.model or 'unknown'}), "
        f"the map says {model} ({expected}): wrong servo, or wrong servo map"
    )


def _missing_cause(
    servo_map: ServoMap,
    missing: list,
    elsewhere: list[FoundServo],
    strangers: list[int],
    baud: int,
) -> str:
    """One line: which IDs are missing and the likely cause of each kind."""
    at = {f.servo_id: f.baud for f in elsewhere}
    lines = [
        f"servo {s.id} ({s.name}) answers at {at[s.id]} baud, not {baud}: set its baud (wrong baud)"
        for s in missing
        if s.id in at
    ]
    silent = [s for s in missing if s.id not in at]
    chain = list(servo_map.servos)
    if silent:
        first = chain.index(silent[0])
        names = ", ".join(f"{s.id} ({s.name})" for s in silent)
        if len(silent) > 1 and silent == chain[first:]:
            prev = chain[first - 1].name if first else "the adapter"
            cause = (
                f"every servo from {silent[0].id} on is silent: the daisy-chain cable between "
                f"{prev} and {silent[0].name}, or their power"
            )
        elif strangers:
            cause = (
                f"ID {', '.join(map(str, strangers))} answers instead, not in the map: that "
                "servo's ID was changed (set it back)"
            )
        else:
            cause = (
                "its cable or power, or its ID was changed; two servos sharing an ID garble "
                "each other's answers (connect one at a time)"
            )
        lines.append(f"no answer from servo {names}: {cause}")
    return "; ".join(lines)
