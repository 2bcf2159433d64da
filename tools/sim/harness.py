"""One scenario end to end: SITL + camera simulator + the real `payload run` + the mission, then
the landing looked up in the scene's label map. Everything it starts is stopped in `finally`.

Mission: wait for the estimator, arm, take off to `alt_m`, fly to `start_ne`, hover `hover_s`,
then precision landing (ArduPilot LAND with PLND_ENABLED=1; PX4 AUTO.PRECLAND with payload's
`px4_mode = local_ned`), or, for the control run (no payload), a plain vertical LAND. Driven over
the harness's pymavlink link (`mission="pymavlink"`) or through MAVSDK on a link of its own
(`mission="mavsdk"`, tools/sim/mission_mavsdk.py); pose, records and touchdown stay on pymavlink.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import procs
from .autopilot import REPO, Sitl, start_ardupilot, start_px4
from .camera import CameraModel, FrameServer, Pose, rotation_ned_from_body
from .gimbal import ARDUPILOT_GIMBAL_PARAMS, gimbal_pose_fn, gimbal_stats
from .metrics import MAX_TARGET_AGE_MS, landing_metrics
from .mission_mavsdk import MavsdkMission, connection_url
from .scene import SimScene
from .tap import MavlinkTap
from .vehicle import HOME_SETTLE_TOL_M, FlightError, StatusText, VehicleLink, same_param, settled

log = logging.getLogger(__name__)

# SITL parameters the harness sets (besides the shipped copter.parm + precland.parm)
ARDUPILOT_PARAMS = {
    "PLND_LAG": 0.25,  # the CPU model's capture->send latency (about 0.3 s), clamped to ArduPilot's max
    # below this rangefinder height a lost target means "keep landing vertically", not "retry": the
    # camera's lowest working height (the model is trained from 4 m up; lower, the view is narrower
    # than the clearance payload asks for, and the simulator's raster has no detail left)
    "PLND_ALT_MIN": 4.0,
    "SIM_SPEEDUP": 1,
}

# PX4 parameters the harness sets over MAVLink (read back) before the flight
PX4_PARAMS = {
    # below this rangefinder height a target gap over 0.5 s in the descent means "final approach":
    # land where it is (PX4's counterpart of PLND_ALT_MIN; default 0.1 m, i.e. search again)
    "PLD_FAPPR_ALT": 4.0,
}

SITL_HOME = "-35.363262,149.165237,584"  # ArduPilot SITL's default home (lat, lon, alt m) for --home-heading
TOUCHDOWN_HEIGHT_M = 0.15  # local height (above the ground level taken at arming) that counts as down


@dataclass
class Scenario:
    scene: SimScene
    autopilot: str = "ardupilot"
    seed: int = 0
    start_ne: tuple[float, float] = (0.0, 0.0)
    alt_m: float = 12.0
    hover_s: float = 6.0
    payload: bool = True
    model: Path | None = None  # None: the shipped model
    backend: str = "auto"
    camera: CameraModel = field(default_factory=CameraModel)
    fps: float = 10.0
    max_target_age_ms: float = MAX_TARGET_AGE_MS
    payload_sets: tuple[str, ...] = ()
    sitl_path: Path | None = None
    px4_path: Path | None = None
    keep: Path | None = None  # keep the work folder (logs) here
    land_timeout_s: float = 120.0
    gimbal_pitch_deg: float | None = None  # a stabilised gimbal pointed this way (ArduPilot); None: fixed
    home_heading_deg: float | None = None  # ArduPilot's heading at home (None: SITL's default, 353)
    mission: str = "pymavlink"  # or "mavsdk": who flies the mission steps


def target_ground_point(rec, pose: Pose | None, cam: CameraModel) -> tuple[float, float] | None:
    """Where a recorded LANDING_TARGET points on the ground (local N, E)."""
    if rec.position_valid and rec.frame == 1:  # PX4 LOCAL_NED: the absolute target
        return rec.x, rec.y
    if pose is None:
        return None
    ray_b = (-math.tan(rec.angle_y), math.tan(rec.angle_x), 1.0)  # ArduPilot's own LOS rebuild
    r = rotation_ned_from_body(pose.roll, pose.pitch, pose.yaw)
    ray_n = r @ ray_b
    if ray_n[2] <= 1e-6:
        return None
    t = -pose.down / ray_n[2]
    return pose.north + t * ray_n[0], pose.east + t * ray_n[1]


def _payload_cmd(sc: Scenario, source: str, connection: str, status: Path) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "payload",
        "run",
        "--source",
        source,
        "--mavlink",
        connection,
        "--backend",
        sc.backend,
        "--status-file",
        str(status),
        "--set",
        f"camera.hfov_deg={sc.camera.hfov_deg}",
        "--set",
        f"mavlink.max_target_age_ms={sc.max_target_age_ms}",
        "--set",
        "service.status_period_s=5",
    ]
    if sc.model is not None:
        cmd += ["--model", str(sc.model)]
    if sc.autopilot == "px4":
        cmd += ["--set", "mavlink.px4_mode=local_ned"]
    if sc.gimbal_pitch_deg is not None:  # payload reads the gimbal's attitude (GIMBAL_DEVICE_ATTITUDE_STATUS)
        cmd += ["--set", "camera.use_gimbal_attitude=true"]
    for s in sc.payload_sets:
        cmd += ["--set", s]
    return cmd


def _wait_ready_and_take_off(v: VehicleLink, sc: Scenario, t0: float) -> None:
    if sc.autopilot == "ardupilot":
        v.wait("'EKF3 IMU0 is using GPS'", lambda: v.text_seen("is using GPS"), 120)
        v.set_ground_here()
        v.set_mode("GUIDED")
    else:
        v.param_set("MIS_TAKEOFF_ALT", sc.alt_m)
        v.wait("PX4 global position and home", lambda: v.tm.home is not None and v.pose() is not None, 90)
        _wait_home_settled(v, 60.0)
        v.set_ground_here()
    _arm(v, 60.0)
    v.takeoff(sc.alt_m)
    v.wait(f"climb to {sc.alt_m} m", lambda: (v.height() or 0.0) > sc.alt_m - 0.6, 60)


def _arm(v: VehicleLink, timeout_s: float) -> None:
    """Arm, retrying every 2 s for up to `timeout_s`: pre-arm checks pass a little after the GPS is in use."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            v.arm()
            return
        except FlightError:
            if time.monotonic() > end:
                raise
            time.sleep(2.0)


def fly(sc: Scenario) -> dict:
    """Fly one scenario; the landing record (see metrics.landing_metrics), or an `error`."""
    work = Path(tempfile.mkdtemp(prefix=f"payload-sim-{sc.autopilot}-"))
    sitl: Sitl | None = None
    vehicle: VehicleLink | None = None
    tap: MavlinkTap | None = None
    server: FrameServer | None = None
    payload_proc: subprocess.Popen | None = None
    mission: MavsdkMission | None = None
    t0 = time.monotonic()
    phases: dict[str, float] = {}
    result: dict = {
        "autopilot": sc.autopilot,
        "seed": sc.seed,
        "payload": sc.payload,
        "scene": sc.scene.name,
        "start_ne": list(sc.start_ne),
        "alt_m": sc.alt_m,
        "mount": "fixed" if sc.gimbal_pitch_deg is None else "gimbal",
        "home_heading_deg": sc.home_heading_deg,
        "mission": sc.mission,
    }
    try:
        if sc.autopilot == "ardupilot":
            gimbal = {} if sc.gimbal_pitch_deg is None else ARDUPILOT_GIMBAL_PARAMS
            home = None if sc.home_heading_deg is None else f"{SITL_HOME},{sc.home_heading_deg:g}"
            sitl = start_ardupilot(
                work, binary=sc.sitl_path, extra_params=ARDUPILOT_PARAMS | gimbal, home=home
            )
        else:
            sitl = start_px4(work, root=sc.px4_path)
        result["instance"] = sitl.instance
        result["pids"] = [sitl.proc.pid]
        if sitl.autopilot == "ardupilot":  # SERIAL0 accepts once the binary is up
            _wait_port(sitl, 30.0)
        vehicle = VehicleLink(sitl.gcs, sc.autopilot, on_text=lambda st: log.info("FC: %s", st.text))
        vehicle.wait("autopilot heartbeat", lambda: vehicle.tm.heartbeat is not None, 60)
        vehicle.request_streams(gimbal=sc.gimbal_pitch_deg is not None)
        if sc.autopilot == "ardupilot":  # a misspelt name in a defaults file is skipped silently
            wanted = ARDUPILOT_PARAMS | gimbal
            got = vehicle.read_params(list(wanted))
            result["autopilot_params"] = got
            wrong = {k: got[k] for k, v in wanted.items() if not same_param(got[k], v)}
            if wrong:
                raise FlightError(f"ArduPilot did not take parameter(s) {wrong} (wanted {wanted})")
        if sc.gimbal_pitch_deg is not None:
            result["gimbal_pitch_deg"] = sc.gimbal_pitch_deg
            vehicle.point_gimbal(sc.gimbal_pitch_deg)
        if sc.autopilot == "px4":
            vehicle.param_set("SDLOG_MODE", _px4_int(-1), 6)
            result["autopilot_params"] = vehicle.set_params(PX4_PARAMS)
        if sc.payload:
            tap = MavlinkTap(*sitl.companion)
            tap.start()
            pose_fn = vehicle.pose if sc.gimbal_pitch_deg is None else gimbal_pose_fn(vehicle.pose)
            server = FrameServer(sc.scene, pose_fn, sc.camera, fps=sc.fps, seed=sc.seed)
            server.start()
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            payload_proc = procs.spawn(
                _payload_cmd(sc, server.source, tap.payload_connection, work / "status.json"),
                cwd=REPO,
                log_path=work / "payload.log",
                env=env,
            )
            result["pids"].append(payload_proc.pid)
        if sc.mission == "mavsdk":
            mission = MavsdkMission(connection_url(sc.autopilot, sitl.instance), sc.autopilot)
            result["mavsdk_discovery_s"] = mission.discovery_s
            mission.wait_ready()
            vehicle.set_ground_here()
            mission.arm()
            mission.take_off(sc.alt_m)
        else:
            _wait_ready_and_take_off(vehicle, sc, t0)
        phases["airborne"] = time.monotonic() - t0
        n, e = sc.start_ne
        end = time.monotonic() + 60
        if mission is not None:
            mission.fly_to(n, e, sc.alt_m)
        else:
            while True:
                vehicle.goto_local(n, e, sc.alt_m)
                p = vehicle.pose()
                if p and math.hypot(p.north - n, p.east - e) < 0.5 and abs(-p.down - sc.alt_m) < 0.8:
                    break
                if time.monotonic() > end:
                    raise FlightError("timed out flying to the start point")
                time.sleep(0.5)
        phases["at_start"] = time.monotonic() - t0
        time.sleep(sc.hover_s)
        t_land = time.monotonic()
        phases["land"] = t_land - t0
        if mission is not None:
            mission.land(precision=sc.payload)
        elif sc.autopilot == "px4" and sc.payload:
            vehicle.set_mode("PRECLAND")
        else:
            vehicle.set_mode("LAND")
        end = t_land + sc.land_timeout_s
        t_touch = None  # touchdown: the first time the height is within TOUCHDOWN_HEIGHT_M of the ground
        while vehicle.tm.armed:
            h = vehicle.height()
            if t_touch is None and h is not None and h <= TOUCHDOWN_HEIGHT_M:
                t_touch = time.monotonic()
            if time.monotonic() > end:
                raise FlightError(f"not landed {sc.land_timeout_s:.0f} s after switching to land")
            if not sitl.alive():
                raise FlightError("SITL exited during the landing")
            time.sleep(0.05)
        t_disarm = time.monotonic()
        t_down = t_touch or t_disarm  # the descent ends at touchdown; disarming follows about 2 s later
        p = vehicle.pose()
        phases["touchdown"] = t_down - t0
        phases["disarmed"] = t_disarm - t0
        result.update(
            landing_metrics(
                scene=sc.scene,
                touchdown=(p.north, p.east),
                t_land=t_land,
                t_down=t_down,
                targets=tap.snapshot() if tap else [],
                texts=list(vehicle.tm.texts),
                ground_of=lambda r: target_ground_point(
                    r, vehicle.pose_at(int(r.time_usec * 1e3)), sc.camera
                ),
                height_at=lambda t: _height(vehicle.pose_at(int(t * 1e9))),
            )
        )
        if sc.gimbal_pitch_deg is not None:
            result["gimbal_samples"] = gimbal_stats(vehicle.tm.gimbal_samples)
            result["gimbal_samples_descent"] = gimbal_stats(vehicle.tm.gimbal_samples, t_land, t_down)
        result["track"] = _track(vehicle)
        if server is not None:
            result["camera_fps"] = _rate(server.send_times)
            result["render_ms_median"] = _median(server.render_ms)
        result.update(_payload_fields(work))
    except FlightError as exc:
        result["error"] = str(exc)
        if sitl is not None:
            result["sitl_log_tail"] = sitl.log_tail(10)
        result.update(_payload_fields(work))  # what payload did meanwhile (starved? no site?)
        pose = vehicle.pose() if vehicle is not None else None
        if pose is not None:  # where the vehicle was when the harness gave up, and how it got there
            result["pose_at_error_ned"] = [round(pose.north, 2), round(pose.east, 2), round(pose.down, 2)]
            result["track"] = _track(vehicle)
    finally:
        result["phases_s"] = {k: round(v, 1) for k, v in phases.items()}
        if vehicle is not None:
            result["autopilot_texts"] = [(round(t.t - t0, 2), t.text) for t in vehicle.tm.texts]
        if payload_proc is not None:
            result["payload_exit"] = procs.stop(payload_proc, 5.0)
        for thing in (mission, server, tap, vehicle):
            if thing is not None:
                thing.stop() if hasattr(thing, "stop") else thing.close()
        if sitl is not None:
            sitl.stop()
        if sc.keep is not None:
            sc.keep.mkdir(parents=True, exist_ok=True)
            for f in work.glob("*.log"):
                shutil.copyfile(f, sc.keep / f"{sc.autopilot}-{sc.seed}-{int(sc.payload)}-{f.name}")
        shutil.rmtree(work, ignore_errors=True)
        result["wall_s"] = round(time.monotonic() - t0, 1)
    return result


def _track(vehicle: VehicleLink) -> list[tuple[float, float, float]]:
    """The vehicle's local (north, east, down) positions through the flight, cm-rounded."""
    return [(round(n, 2), round(e, 2), round(d, 2)) for _, n, e, d in vehicle.tm.track]


def _payload_fields(work: Path) -> dict:
    """payload's last status file (`payload_status`) and its headline figures as `payload_*` fields."""
    status = _read_json(work / "status.json")
    out: dict = {"payload_status": status}
    for key in ("targets_sent", "stale_dropped", "inference_ms", "processed_fps", "latency_ms_p50"):
        if key in status:
            out[f"payload_{key}"] = status[key]
    return out


def _wait_home_settled(v: VehicleLink, timeout_s: float, window_s: float = 4.0) -> None:
    """PX4 re-sends HOME_POSITION while its estimator converges; take off only once its altitude held
    within HOME_SETTLE_TOL_M for `window_s` (else the AMSL take-off altitude is off by the change)."""
    end = time.monotonic() + timeout_s
    samples: list[tuple[float, float]] = []
    while time.monotonic() < end:
        home, now = v.tm.home, time.monotonic()
        if home is None:
            samples.clear()
        else:
            samples.append((now, home[2]))
            if settled(samples, now, window_s, HOME_SETTLE_TOL_M):
                return
        time.sleep(0.2)
    raise FlightError(f"PX4 home altitude did not settle in {timeout_s:.0f} s")


def _height(pose: Pose | None) -> float | None:
    return None if pose is None else -pose.down


def _px4_int(v: int) -> float:
    import struct

    return struct.unpack("<f", struct.pack("<i", v))[0]


def _wait_port(sitl: Sitl, timeout_s: float) -> None:
    import socket

    port = int(sitl.gcs.rsplit(":", 1)[1])
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not sitl.alive():
            raise FlightError(f"SITL exited at start-up: {sitl.log_tail(5)}")
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise FlightError(f"SITL port {port} did not open in {timeout_s:.0f} s")


def _rate(times: list[float]) -> float:
    return round((len(times) - 1) / (times[-1] - times[0]), 2) if len(times) > 2 else 0.0


def _median(xs: list[float]) -> float:
    return round(sorted(xs)[len(xs) // 2], 2) if xs else 0.0


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def texts_since(texts: list[StatusText], t: float) -> list[StatusText]:
    return [x for x in texts if x.t >= t]
