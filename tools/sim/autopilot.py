"""Start and stop the SITL autopilots in a temporary directory, on an instance whose ports are free.

ArduCopter SITL (`arducopter -I N`): TCP 5760+10N is SERIAL0 (the harness, as GCS: the simulation
waits for it), 5762+10N SERIAL1 (the companion: payload). PX4 SIH (`px4 -i N`): UDP, the GCS link
listens on 18570+N and the onboard link on 14580+N; both answer whoever sent last.

Paths: `--sitl PATH` / $PAYLOAD_SIM_ARDUCOPTER (the binary; its folder holds copter.parm and
precland.parm, or $PAYLOAD_SIM_ARDUCOPTER_PARAMS names them comma-separated), `--px4 PATH` /
$PAYLOAD_SIM_PX4 (the px4 folder with bin/px4 and etc/).
"""

from __future__ import annotations

import os
import socket
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from . import procs

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"


def default_arducopter() -> Path:
    return Path(os.environ.get("PAYLOAD_SIM_ARDUCOPTER", SHARED / "sitl" / "arducopter"))


def default_px4() -> Path:
    return Path(os.environ.get("PAYLOAD_SIM_PX4", SHARED / "px4"))


def missing_reason(autopilot: str, path: Path | None = None) -> str | None:
    """Why this autopilot cannot run here (None when it can)."""
    if autopilot == "ardupilot":
        p = path or default_arducopter()
        if not p.is_file() or not os.access(p, os.X_OK):
            return f"ArduCopter SITL binary {p} not found (set --sitl or PAYLOAD_SIM_ARDUCOPTER)"
        return None
    p = (path or default_px4()) / "bin" / "px4"
    if not p.is_file():
        return f"PX4 SITL binary {p} not found (set --px4 or PAYLOAD_SIM_PX4)"
    return None


@dataclass
class Sitl:
    """A running SITL: where the harness (gcs) and the payload (companion) connect."""

    autopilot: str
    instance: int
    workdir: Path
    proc: subprocess.Popen
    gcs: str  # pymavlink connection string for the harness
    companion: tuple[str, int]  # (kind "tcp"/"udp", port) where the companion link is served
    log_path: Path = field(default=Path())

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        procs.stop(self.proc, 5.0)

    def log_tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def _ardupilot_ports(n: int) -> list[tuple[int, int]]:
    base = 5760 + 10 * n
    tcp = [(base + k, socket.SOCK_STREAM) for k in range(4)]
    return [*tcp, (5501 + 10 * n, socket.SOCK_DGRAM), (9002 + 10 * n, socket.SOCK_DGRAM)]


def start_ardupilot(
    workdir: Path,
    *,
    binary: Path | None = None,
    params: list[Path] | None = None,
    extra_params: dict[str, float] | None = None,
    speedup: float = 1.0,
    home: str | None = None,
) -> Sitl:
    """ArduCopter SITL (quad, +) with copter.parm, precland.parm and `extra_params` as defaults."""
    binary = binary or default_arducopter()
    if params is None:
        env_params = os.environ.get("PAYLOAD_SIM_ARDUCOPTER_PARAMS")
        params = (
            [Path(p) for p in env_params.split(",")]
            if env_params
            else [binary.parent / "copter.parm", binary.parent / "precland.parm"]
        )
    files = [str(p) for p in params]
    if extra_params:
        extra = workdir / "harness.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in extra_params.items()))
        files.append(str(extra))
    n = procs.pick_instance(_ardupilot_ports)
    cmd = [str(binary), f"-I{n}", "--model", "+", "--speedup", str(speedup), "--defaults", ",".join(files)]
    if home:
        cmd += ["--home", home]
    log_path = workdir / "arducopter.log"
    proc = procs.spawn(cmd, cwd=workdir, log_path=log_path)
    base = 5760 + 10 * n
    return Sitl("ardupilot", n, workdir, proc, f"tcp:127.0.0.1:{base}", ("tcp", base + 2), log_path)


def _px4_ports(n: int) -> list[tuple[int, int]]:
    udp = socket.SOCK_DGRAM
    return [
        (18570 + n, udp),
        (14580 + n, udp),
        (14540 + n, udp),
        (4560 + n, socket.SOCK_STREAM),
        (14280 + n, udp),
        (13030 + n, udp),
    ]


def start_px4(workdir: Path, *, root: Path | None = None) -> Sitl:
    """PX4 SIH quad (sihsim_quadx), headless, logging off, from a private folder of links to bin/px4."""
    root = root or default_px4()
    bindir = workdir / ".bin"
    bindir.mkdir(parents=True, exist_ok=True)
    (bindir / "px4").symlink_to(root / "bin" / "px4")
    links = root / "links.txt"
    for name in links.read_text().split() if links.exists() else []:
        (bindir / name).symlink_to("px4")
    alias = root / "bin" / "px4-alias.sh"
    if alias.exists():
        (bindir / "px4-alias.sh").write_bytes(alias.read_bytes())
    n = procs.pick_instance(_px4_ports, first=1, last=9)
    env = dict(
        os.environ,
        PX4_SIM_MODEL="sihsim_quadx",
        PX4_SIMULATOR="sihsim",
        HEADLESS="1",
        PATH=f"{bindir}:{os.environ.get('PATH', '')}",
    )
    log_path = workdir / "px4.log"
    proc = procs.spawn(
        [str(bindir / "px4"), "-i", str(n), "-d", str(root / "etc")], cwd=workdir, log_path=log_path, env=env
    )
    return Sitl("px4", n, workdir, proc, f"udpout:127.0.0.1:{18570 + n}", ("udp", 14580 + n), log_path)
