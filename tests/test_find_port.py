"""Finding the arm's port by unplugging its USB adapter (``picker hw find-port``, ``picker
bringup --port find``): the listings of serial ports are fed in as the hardware boundary
(before the unplug, after it, after the replug)."""

from __future__ import annotations

import pytest

from picker.cli import main
from picker.hardware import find_port as fp
from picker.hardware.find_port import FindPortError, find_port


def _listings(*seqs: list[str]):
    it = iter(seqs)
    return lambda: next(it)


def _ask(prompts: list[str]):
    return lambda text: prompts.append(text)


def test_the_one_port_gone_is_the_arms() -> None:
    prompts: list[str] = []
    listing = _listings(
        ["/dev/ttyS0", "/dev/ttyUSB0"], ["/dev/ttyS0"], ["/dev/ttyS0", "/dev/ttyUSB0"]
    )
    assert find_port(listing, _ask(prompts), say=lambda line: None) == "/dev/ttyUSB0"
    assert "unplug" in prompts[0] and "plug the arm's USB adapter back in" in prompts[1]


def test_a_port_that_comes_back_renamed_is_the_new_name() -> None:
    listing = _listings(["/dev/ttyUSB0"], [], ["/dev/ttyUSB1"])
    assert find_port(listing, _ask([]), say=lambda line: None) == "/dev/ttyUSB1"


def test_no_port_gone_is_an_error_naming_the_ports() -> None:
    listing = _listings(["/dev/ttyS0", "/dev/ttyUSB0"], ["/dev/ttyS0", "/dev/ttyUSB0"])
    with pytest.raises(FindPortError, match="no port went away") as e:
        find_port(listing, _ask([]), say=lambda line: None)
    assert "/dev/ttyS0, /dev/ttyUSB0" in str(e.value) and "run find-port again" in str(e.value)


def test_two_ports_gone_lists_both() -> None:
    listing = _listings(["/dev/ttyACM0", "/dev/ttyUSB0", "/dev/ttyS0"], ["/dev/ttyS0"])
    with pytest.raises(FindPortError, match="2 ports went away: /dev/ttyACM0, /dev/ttyUSB0"):
        find_port(listing, _ask([]), say=lambda line: None)


def test_no_ports_at_all_says_to_plug_the_adapter_in() -> None:
    with pytest.raises(FindPortError, match="no serial ports found: plug the arm's USB"):
        find_port(_listings([]), _ask([]), say=lambda line: None)


def test_hw_find_port_prints_the_port(monkeypatch, capsys) -> None:
    monkeypatch.setattr(fp, "usb_serial_ports", _listings(["/dev/ttyUSB0"], [], ["/dev/ttyUSB0"]))
    monkeypatch.setattr("builtins.input", lambda text: "")
    assert main(["hw", "find-port"]) == 0
    assert "the arm's port: /dev/ttyUSB0" in capsys.readouterr().out


def test_hw_find_port_with_nothing_gone_exits_2(monkeypatch, capsys) -> None:
    monkeypatch.setattr(fp, "usb_serial_ports", _listings(["/dev/ttyUSB0"], ["/dev/ttyUSB0"]))
    monkeypatch.setattr("builtins.input", lambda text: "")
    assert main(["hw", "find-port"]) == 2
    assert "error: no port went away" in capsys.readouterr().err


def test_bringup_port_find_uses_the_port_found(monkeypatch, tmp_path, capsys) -> None:
    """``bringup --port find``: the port found is the one the bring-up records (the bus step
    is stopped at once: there is no arm on it)."""
    import picker.bringup as bringup

    monkeypatch.setattr(fp, "usb_serial_ports", _listings(["/dev/ttyUSB7"], [], ["/dev/ttyUSB7"]))
    monkeypatch.setattr("builtins.input", lambda text: "")
    seen: list[str] = []

    def stop(setup):
        seen.append(setup.port)
        return bringup.StepResult("fail", "stopped", "test")

    monkeypatch.setattr(bringup, "step_bus", stop)
    argv = ["bringup", "--port", "find", "--camera", "0", "--out", str(tmp_path / "r"), "--yes"]
    assert main(argv) == 1
    assert seen == ["/dev/ttyUSB7"]
    assert 'port = "/dev/ttyUSB7"' in (tmp_path / "r" / "rig.toml").read_text()
