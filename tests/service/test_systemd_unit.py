"""systemd/payload.service: the keys the issue asks for; `systemd-analyze verify` clean where available."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "systemd" / "payload.service"


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> values (repeatable keys keep every value); comments and blanks skipped."""
    out: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = out.setdefault(line[1:-1], {})
            continue
        assert section is not None, f"key outside a section: {line}"
        assert "=" in line, f"not KEY=VALUE: {line}"
        key, value = line.split("=", 1)
        section.setdefault(key.strip(), []).append(value.strip())
    return out


def test_unit_has_notify_watchdog_restart_user_and_hardening():
    u = parse_unit(UNIT.read_text())
    s = u["Service"]
    assert s["Type"] == ["notify"] and int(s["WatchdogSec"][0]) >= 4
    assert s["Restart"] == ["on-failure"]
    assert s["User"] == ["payload"] and "payload run" in s["ExecStart"][0]
    for key, value in [
        ("NoNewPrivileges", "yes"),
        ("ProtectSystem", "strict"),
        ("PrivateTmp", "yes"),
        ("DevicePolicy", "closed"),
        ("StandardOutput", "journal"),
    ]:
        assert s[key] == [value], key
    allowed = " ".join(s["DeviceAllow"])
    for dev in ("char-ttyAMA", "char-video4linux", "char-usb_device"):
        assert dev in allowed
    assert u["Install"]["WantedBy"] == ["multi-user.target"]


def _verify(unit: Path) -> str:
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=30)
    return (r.stdout + r.stderr).strip()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify_is_clean(tmp_path):
    # verify insists that ExecStart exists: point it at a binary this machine has
    text = UNIT.read_text().replace("/opt/payload/venv/bin/payload", shutil.which("true"))
    good = tmp_path / "payload.service"
    good.write_text(text)
    assert _verify(good) == ""
    bad = tmp_path / "bad.service"
    bad.write_text(text.replace("Type=notify", "Type=notifyy"))
    assert "notifyy" in _verify(bad)  # the check can fail
