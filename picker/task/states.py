"""States, events and the transition table the pick-and-place machine runs from.

The table is data: :class:`~picker.task.machine.PickAndPlace` looks up every next state
here, and ``picker run --graph FILE`` draws the diagram from the same table, so the picture
cannot drift from the code. FAULT is reachable from every state (a servo alarm, a frozen
camera, an unsafe command, Ctrl-C): the arm stops where it is and the run says why.
"""

from __future__ import annotations

from enum import Enum


class State(Enum):
    INIT = "INIT"  #: connect, safe start
    HOME = "HOME"  #: move to the home (first survey) pose
    SURVEY = "SURVEY"  #: move to the next survey pose
    DETECT = "DETECT"  #: run the detector, locate the blocks on the table
    SELECT = "SELECT"  #: take the next block in the planned order
    APPROACH = "APPROACH"  #: coarse move above it, from the detection and a pose estimate
    ALIGN = "ALIGN"  #: visual servoing on its four fiducials
    GRASP = "GRASP"  #: descend by the camera-to-gripper offset, close, verify
    LIFT = "LIFT"
    TRANSPORT = "TRANSPORT"  #: to above the bin of its class
    PLACE = "PLACE"  #: descend into the bin
    RELEASE = "RELEASE"
    RETREAT = "RETREAT"
    DONE = "DONE"  #: back home, report
    FAULT = "FAULT"  #: motion stopped safely; the reason is reported


class Event(Enum):
    OK = "ok"
    MORE = "more survey poses"
    SURVEYED = "all poses surveyed"
    NEXT = "next block"
    NONE_LEFT = "no block left"
    LOOK_AGAIN = "blocks placed: survey again"
    SKIP = "block skipped"
    LOST = "fiducials lost"
    RETRY = "retry"
    FAILED = "failed"
    DROPPED = "block dropped"
    FAULT = "fault"


S, E = State, Event

#: (state, event) -> next state. Every state also goes to FAULT on Event.FAULT.
TRANSITIONS: dict[tuple[State, Event], State] = {
    (S.INIT, E.OK): S.HOME,
    (S.HOME, E.OK): S.SURVEY,
    (S.SURVEY, E.OK): S.DETECT,
    (S.DETECT, E.MORE): S.SURVEY,
    (S.DETECT, E.SURVEYED): S.SELECT,
    (S.SELECT, E.NEXT): S.APPROACH,
    (S.SELECT, E.NONE_LEFT): S.DONE,
    (S.SELECT, E.LOOK_AGAIN): S.HOME,
    (S.APPROACH, E.OK): S.ALIGN,
    (S.APPROACH, E.SKIP): S.SELECT,
    (S.ALIGN, E.OK): S.GRASP,
    (S.ALIGN, E.LOST): S.HOME,  # re-survey and detect again
    (S.ALIGN, E.FAILED): S.SELECT,
    (S.GRASP, E.OK): S.LIFT,
    (S.GRASP, E.RETRY): S.ALIGN,
    (S.GRASP, E.FAILED): S.SELECT,
    (S.LIFT, E.OK): S.TRANSPORT,
    (S.LIFT, E.DROPPED): S.HOME,
    (S.TRANSPORT, E.OK): S.PLACE,
    (S.TRANSPORT, E.DROPPED): S.HOME,
    (S.PLACE, E.OK): S.RELEASE,
    (S.RELEASE, E.OK): S.RETREAT,
    (S.RETREAT, E.OK): S.SELECT,
}
for _s in State:
    if _s not in (S.DONE, S.FAULT):
        TRANSITIONS[(_s, E.FAULT)] = S.FAULT

TERMINAL = frozenset({State.DONE, State.FAULT})


def next_state(state: State, event: Event) -> State:
    """The state after ``event`` in ``state``.

    Raises:
        KeyError: the table has no such transition (a bug in a state handler).

    Example:
        >>> next_state(State.GRASP, Event.RETRY)
        <State.ALIGN: 'ALIGN'>
    """
    try:
        return TRANSITIONS[(state, event)]
    except KeyError:
        raise KeyError(f"no transition from {state.value} on {event.value!r}") from None


def graph(fmt: str = "mermaid") -> str:
    """The state diagram from :data:`TRANSITIONS`: ``"mermaid"`` or ``"dot"`` (Graphviz).

    FAULT edges are drawn once, from a note, rather than from every state.
    """
    edges = [(a, e, b) for (a, e), b in TRANSITIONS.items() if b is not S.FAULT]
    if fmt == "mermaid":
        lines = ["stateDiagram-v2", "    [*] --> INIT"]
        lines += [f"    {a.value} --> {b.value}: {e.value}" for a, e, b in edges]
        lines += ["    DONE --> [*]", "    FAULT --> [*]"]
        lines.append("    note right of FAULT: from every state on a fault or Ctrl-C")
        return "\n".join(lines) + "\n"
    if fmt == "dot":
        lines = ["digraph pick_and_place {", "  rankdir=TB;", "  node [shape=box];"]
        lines += [f'  {a.value} -> {b.value} [label="{e.value}"];' for a, e, b in edges]
        lines.append('  ANY [shape=plaintext, label="every state"];')
        lines.append('  ANY -> FAULT [label="fault / Ctrl-C", style=dashed];')
        lines.append("}")
        return "\n".join(lines) + "\n"
    raise ValueError(f"unknown graph format {fmt!r}: expected 'mermaid' or 'dot'")
