"""protocol/dialect.py: the generated dialect is the XML one."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from protocol import dialect


@pytest.mark.slow
def test_dialect_regenerates_from_xml(tmp_path: Path) -> None:
    path = dialect.generate(tmp_path)
    spec = importlib.util.spec_from_file_location("regenerated", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.MAVLINK_MSG_ID_RANGING_BEACON == 43100
    assert mod.MAVLINK_MSG_ID_TELEMETRIC_FIX == 43101
    assert mod.MAVLINK_MSG_ID_SIM_TRUTH == 43102
    # common.xml is included: the standard messages are there too
    assert mod.MAVLINK_MSG_ID_GLOBAL_POSITION_INT == 33
    # and it is the same code the cache holds
    assert path.read_text() == Path(dialect.load_dialect().__file__).read_text()
