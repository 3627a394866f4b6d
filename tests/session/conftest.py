"""The session tests replay logs written by the replay tests' fixture."""

from tests.replay.conftest import written  # noqa: F401  (a fixture, used by test_verify)
