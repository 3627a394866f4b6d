"""``swarm device list | probe | firmware`` against fake Falcons named by SWARM_USB_BACKEND.

The backends come from a module written into a temporary folder, as a user's own pyusb backend
outside the project would, and reach the commands only through the environment variable.
"""

from __future__ import annotations

import json
import math
import textwrap

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.device.falcon.firmware import synthetic_image

runner = CliRunner()

BACKENDS = textwrap.dedent("""
    from swarmcli.device.falcon import fake

    def none():
        return fake.get_backend(devices=0)

    def two():
        return fake.get_backend(devices=2, serials=("AAA1", "BBB2"), firmware_running=True,
                                homed=True)

    def no_firmware():
        return fake.get_backend(homed=True)

    def unhomed():
        return fake.get_backend(firmware_running=True, homing_after=10**9)

    def forbidden():
        return fake.get_backend(permission_denied=True)

    def pressed():
        return fake.get_backend(firmware_running=True, homed=True, buttons=lambda t: 0b0101,
                                trajectory=lambda t: (0.01, -0.02, 0.13))
""")


@pytest.fixture
def backends(tmp_path, monkeypatch):
    (tmp_path / "my_usb_backends.py").write_text(BACKENDS)
    monkeypatch.syspath_prepend(str(tmp_path))

    def use(name: str) -> dict:
        spec = name if ":" in name else f"my_usb_backends:{name}"
        return {"SWARM_USB_BACKEND": spec, "SWARM_FALCON_FIRMWARE": ""}

    return use


def invoke(args: list[str], env: dict):
    return runner.invoke(app, args, env=env)


def one_error_line(result) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[0]


# -- list ------------------------------------------------------------------------------------


def test_list_shows_each_falcon_and_its_firmware(backends):
    result = invoke(["device", "list"], backends("two"))
    assert result.exit_code == 0, result.output
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("Falcon 0: ") and "serial AAA1" in lines[0]
    assert "serial BBB2" in lines[1] and lines[1].endswith("firmware running")


def test_list_json_says_whether_firmware_runs(backends):
    result = invoke(["device", "list", "--json"], backends("no_firmware"))
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.stdout)["falcons"]
    assert row["firmware"] == "not running" and row["serial"] == "FAKE0001"
    assert row["error"] is None


def test_list_with_none_connected(backends):
    result = invoke(["device", "list"], backends("none"))
    assert result.exit_code == 0 and "no Novint Falcon found" in result.stdout
    assert json.loads(invoke(["device", "list", "--json"], backends("none")).stdout) == {
        "falcons": []}


def test_list_shows_permission_denied_with_the_udev_rule(backends):
    result = invoke(["device", "list", "--json"], backends("forbidden"))
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.stdout)["falcons"]
    assert row["firmware"] is None and 'ATTRS{idProduct}=="cb48"' in row["error"]


def test_a_bad_backend_setting_is_one_line_exit_2(backends):
    result = invoke(["device", "list"], backends("no_such_module_xyz:get"))
    assert result.exit_code == 2
    assert "SWARM_USB_BACKEND" in one_error_line(result)


# -- probe -----------------------------------------------------------------------------------


def test_probe_json_reports_homing_position_buttons_and_rate(backends):
    result = invoke(["device", "probe", "--seconds", "0.5", "--json"], backends("pressed"))
    assert result.exit_code == 0, result.output
    d = json.loads(result.stdout)
    assert d["homed"] is True and d["buttons"] == 0b0101
    assert d["position_m"] == pytest.approx([0.01, -0.02, 0.13], abs=3e-4)
    assert d["loop_hz"] > 0 and d["replies"] > 10
    assert d["firmware"] == "running" and d["force_N"] == [0.0, 0.0, 0.0]  # haptics off


def test_probe_of_an_unhomed_falcon_says_how_to_home_it(backends):
    result = invoke(["device", "probe", "--seconds", "0.3"], backends("unhomed"))
    assert result.exit_code == 0, result.output
    assert "NOT homed" in result.stdout
    assert "all the way out, then push it straight all the way in" in result.stdout


def test_probe_spring_renders_a_force_within_the_limit(backends):
    result = invoke(["device", "probe", "--seconds", "0.3", "--json", "--haptics", "spring",
                     "--max-force", "2"], backends("pressed"))
    assert result.exit_code == 0, result.output
    force = json.loads(result.stdout)["force_N"]
    size = math.sqrt(sum(f * f for f in force))
    assert 0.5 < size <= 2.0 and force[0] < 0 and force[1] > 0  # back toward the centre


def test_probe_loads_firmware_from_the_option_or_says_where_to_get_it(backends, tmp_path):
    result = invoke(["device", "probe", "--seconds", "0.2"], backends("no_firmware"))
    assert result.exit_code == 2
    line = one_error_line(result)
    assert "--firmware PATH" in line and "SWARM_FALCON_FIRMWARE" in line
    image = tmp_path / "fw.bin"
    image.write_bytes(synthetic_image())
    result = invoke(["device", "probe", "--seconds", "0.2", "--json", "--firmware", str(image)],
                    backends("no_firmware"))
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["firmware"] == "loaded"


def test_probe_refuses_too_much_force_and_permission_denied_is_one_line(backends):
    result = invoke(["device", "probe", "--max-force", "12"], backends("pressed"))
    assert result.exit_code == 2 and "max-force" in one_error_line(result)
    result = invoke(["device", "probe", "--seconds", "0.2"], backends("forbidden"))
    assert result.exit_code == 3
    assert "udev" in one_error_line(result)


def test_probe_selects_a_falcon_by_serial(backends):
    result = invoke(["device", "probe", "--seconds", "0.2", "--json", "--falcon", "BBB2"],
                    backends("two"))
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["serial"] == "BBB2"
    result = invoke(["device", "probe", "--seconds", "0.2", "--falcon", "CCC3"],
                    backends("two"))
    assert result.exit_code == 3 and "CCC3" in one_error_line(result)


# -- firmware --------------------------------------------------------------------------------


def test_firmware_validates_and_loads(backends, tmp_path):
    image = tmp_path / "fw.bin"
    image.write_bytes(synthetic_image(words=32))
    result = invoke(["device", "firmware", str(image)], backends("no_firmware"))
    assert result.exit_code == 0, result.output
    assert "valid boot table" in result.stdout and "94 bytes, 1 blocks" in result.stdout
    assert result.stdout.strip().endswith("firmware loaded and running")
    assert "not one of the known Novint images" in result.stderr  # a warning, not an error


def test_firmware_check_only_validates(backends, tmp_path):
    image = tmp_path / "fw.bin"
    image.write_bytes(synthetic_image())
    result = invoke(["device", "firmware", "--check", str(image)], backends("forbidden"))
    assert result.exit_code == 0 and "valid boot table" in result.stdout  # device not opened


def test_firmware_rejects_a_file_that_is_not_a_boot_table(backends, tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\x00\x01" * 100)
    result = invoke(["device", "firmware", str(bad)], backends("no_firmware"))
    assert result.exit_code == 2 and "boot-table key" in one_error_line(result)
    result = invoke(["device", "firmware", str(tmp_path / "missing.bin")],
                    backends("no_firmware"))
    assert result.exit_code == 2 and "not found" in one_error_line(result)
