"""Fixtures of the Falcon tests: fake backends, an opened Falcon, synthetic firmware files."""

from __future__ import annotations

import pytest

from swarmcli.device.falcon import fake, firmware
from swarmcli.device.falcon.driver import Falcon
from swarmcli.device.falcon.transport import ENV_BACKEND


@pytest.fixture(autouse=True)
def _no_env_backend(monkeypatch):
    """Tests choose their backend explicitly; a user's SWARM_USB_BACKEND must not leak in."""
    monkeypatch.delenv(ENV_BACKEND, raising=False)
    monkeypatch.delenv(firmware.ENV_VAR, raising=False)


@pytest.fixture
def make_backend():
    """``make_backend(**options)``: a fresh fake pyusb backend (see fake.get_backend)."""
    return fake.get_backend


@pytest.fixture
def image():
    """A validated synthetic boot table of 3 blocks, large enough for several upload chunks."""
    return firmware.validate_image(firmware.synthetic_image(words=40, blocks=3))


@pytest.fixture
def image_file(tmp_path, image):
    path = tmp_path / "synthetic_firmware.bin"
    path.write_bytes(image.data)
    return path


@pytest.fixture
def running():
    """(backend, Falcon) with the firmware already running and the grip homed; closed after."""
    backend = fake.get_backend(firmware_running=True, homed=True)
    falcon = Falcon.open(backend=backend)
    yield backend, falcon
    falcon.close()
